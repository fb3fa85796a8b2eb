"""What every solver returns: one shape for IDDP, the DDP baseline and the peers."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: the only status values a solver may report
STATUSES = ("converged", "max_iter", "diverged", "error")


@dataclass
class Result:
    """Outcome of one solve.

    ``trace`` holds one dict per iteration with at least ``primal_residual``,
    ``dual_residual``, ``mu`` and ``alpha`` (NaN where a solver has no such notion).
    """

    status: str
    xs: np.ndarray
    us: np.ndarray
    iterations: int
    trace: list[dict] = field(default_factory=list)
    lams: np.ndarray | None = None  # stage multipliers (N, nc): dynamics rows first
    lamT: np.ndarray | None = None  # terminal multipliers
    K: np.ndarray | None = None  # feedback gains δu = K δx (N, nu, ndx), where the solver has them
    timings: dict[str, float] = field(default_factory=dict)  # seconds per phase, where the solver reports them
    message: str = ""
    solver: str = ""

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        # one rule for every solver: a trajectory with NaN/inf is a divergence, whatever the solver said
        if self.status != "error" and not _finite(self.xs, self.us):
            self.status = "diverged"
            self.message = "non-finite trajectory" + (f"; {self.message}" if self.message else "")

    @property
    def solver_converged(self) -> bool:
        """The solver's own verdict (the harness decides `success` separately)."""
        return self.status == "converged"


def _finite(*arrays) -> bool:
    try:
        return all(bool(np.all(np.isfinite(np.asarray(a, float)))) for a in arrays)
    except (TypeError, ValueError):  # ragged or non-numeric: the harness's evaluation reports it
        return True
