"""The solver plug-in interface the runners use.

A plug-in is one module + one YAML (``configs/solver/<name>.yaml`` with
``_target_``). It receives the problem *specification*, the integrator and the
time step, and decides how to transcribe them: IDDP and the NLP peers use the
implicit transcription with hard constraints, penalty baselines turn hard terms
into ``w_g‖r‖²``, Crocoddyl compiles the terms into native models. Every
plug-in starts from the same initial guess policy (`problems.spec.initial_guess`).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

from solvers.result import Result


class Solver(ABC):
    name: str = ""
    #: hard task constraints are handled as quadratic penalties (the harness still measures them)
    penalty: bool = False
    #: integrator names this solver accepts (None = any)
    integrators: tuple[str, ...] | None = None

    def __init__(self, **options):
        self.options = dict(options)

    def check_integrator(self, integrator) -> None:
        if self.integrators is not None and integrator.name not in self.integrators:
            raise ValueError(f"solver {self.name!r} supports integrator in {list(self.integrators)}, "
                             f"got {integrator.name!r}")

    @abstractmethod
    def solve_problem(self, spec, integrator, dt: float, callback=None) -> Result:
        """Transcribe and solve; ``callback(entry)`` is called once per iteration with the trace entry."""


def options_from_dict(cls, d: dict | None, solver: str):
    """A solver's options dataclass from a config dict; an unknown key is an error listing the known ones."""
    d = dict(d or {})
    known = set(cls.__dataclass_fields__)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown {solver} option(s) {unknown}; allowed: {sorted(known)}")
    return cls(**d)


class UnsupportedProblem(ValueError):
    """A solver cannot take this problem (a term it has no model for, a state it cannot represent)."""
