"""Up-front validation of a sweep that composes one job per swept value, not every job.

Before launching, Hydra's sweeper composes the configuration of *every* job of a batch in the
parent process, one after the other (`Sweeper.validate_batch_is_legal`), then each job composes
its own again. A composition takes ~0.25 s here, so the up-front pass alone costs ~0.25 s per run,
serially: 3–4 min of `make tables` (about 800 runs) with both cores waiting.

What that pass catches is an override that cannot be composed: an unknown group option
(``method=ipopt_eulr``), an unknown key, a type error. Each of those belongs to one
``key=value`` override, so composing a set of jobs in which every ``key=value`` of the batch
occurs at least once catches every one of them. The greedy cover below picks, in launch order,
each job that brings a pair not seen yet: for ``method`` (10 values) × ``dt`` (4) × ``seed`` (10)
that is 10 compositions instead of 400. A failure that only a *combination* of values produces is
still caught, later, by that job's own composition (Hydra then stops the sweep; every finished
run has its record). Values that are not composition errors (``dt`` not dividing ``T``, a foreign
``_target_``) are refused per job by `runners.solve` in any case.
"""
from __future__ import annotations

import contextlib
from collections.abc import Sequence


def override_pairs(overrides: Sequence[str]) -> set[tuple[str, str]]:
    """``(key, value)`` of each override string, the key with its ``+``/``++``/``~`` prefix."""
    pairs = set()
    for o in overrides:
        key, sep, value = str(o).partition("=")
        pairs.add((key.strip(), value.strip() if sep else ""))
    return pairs


def covering_jobs(batch: Sequence[Sequence[str]]) -> list[Sequence[str]]:
    """The jobs of ``batch``, in order, that each bring a ``key=value`` no earlier pick has: every
    pair of the batch occurs in at least one picked job."""
    seen: set[tuple[str, str]] = set()
    picked = []
    for job in batch:
        new = override_pairs(job) - seen
        if new or not picked:
            picked.append(job)
            seen |= new
    return picked


@contextlib.contextmanager
def covering_validation():
    """Within the block, Hydra sweepers validate `covering_jobs` of each batch instead of every job."""
    from hydra.plugins.sweeper import Sweeper

    original = Sweeper.validate_batch_is_legal

    def validate_batch_is_legal(self, batch):
        return original(self, covering_jobs(batch))

    Sweeper.validate_batch_is_legal = validate_batch_is_legal
    try:
        yield
    finally:
        Sweeper.validate_batch_is_legal = original
