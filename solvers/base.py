"""The solver plug-in contract.

A plug-in is one module + one YAML (``configs/solver/<name>.yaml`` with ``_target_``):

* ``Options``: a dataclass holding every key of the YAML (defaults equal to the YAML's, checked by
  tests/solvers/test_solver_contract.py), validated when the plug-in is constructed: a bad value fails before
  any work, naming its key (``solver.<key>``);
* ``schemes``: the integration schemes (integrator names) it accepts (None = any), ``transcription``: how the harness
  hands it the task — ``hard`` (the implicit OCP with hard constraints), ``penalty`` (hard terms as
  ``w_g‖r‖²``, eq. 32) or ``native`` (the solver builds its own model from the task: Crocoddyl, CSQP);
* ``prepare(problem, callback)``: everything before the first iteration (building models, code
  generation, warm-up), untimed; ``run()``: the solve, **timed by the harness**; ``result()``.

`Solver.solve_problem` is the harness's sequence, in one place: transcribe once, the shared guess
(`problems.spec.initial_guess`), prepare, time run, result. Solvers see the OCP (and, the native
ones, the task spec); none of them imports or inspects an integrator.
"""
from __future__ import annotations

import dataclasses
import hashlib
import sys
import time
from abc import ABC, abstractmethod
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import numpy as np

from solvers.result import Result

TRANSCRIPTIONS = ("hard", "penalty", "native")


class SolverOptions:
    """Mixin of the plug-ins' option dataclasses: construction from a config dict, validation."""

    #: the plug-in name used in messages
    solver_name: ClassVar[str] = "solver"

    @classmethod
    def from_dict(cls, d: dict | None, solver: str | None = None):
        opt = options_from_dict(cls, d, solver or cls.solver_name)
        opt.validate()
        return opt

    def validate(self) -> None:
        """Check every value; errors name the config key (``solver.<key>``)."""

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class NoOptions(SolverOptions):
    """The options of a plug-in that has none (any key is an error)."""


@dataclass
class Problem:
    """What the harness hands a plug-in: the transcribed OCP (None for a ``native`` solver), the shared
    initial guess, and the task itself with its time step and integrator name (for ``native`` solvers,
    which build their own model from the terms)."""

    ocp: Any
    xs0: np.ndarray
    us0: np.ndarray
    spec: Any
    dt: float
    integrator: str


class Solver(ABC):
    name: str = ""
    #: hard task constraints are handled as quadratic penalties (the harness still measures them)
    penalty: bool = False
    #: integrator names this solver accepts (None = any)
    schemes: tuple[str, ...] | None = None
    #: how the harness transcribes the task for this solver (`TRANSCRIPTIONS`)
    transcription: str = "hard"
    #: the options dataclass (a `SolverOptions`)
    Options: type = NoOptions

    def __init__(self, **options):
        self.opt = self.Options.from_dict(options, self.name)
        self.options = self.opt.as_dict()

    def check_integrator(self, integrator) -> None:
        if self.schemes is not None and integrator.name not in self.schemes:
            raise ValueError(f"solver {self.name!r} supports integrator in {list(self.schemes)}, "
                             f"got {integrator.name!r}")

    def transcribe_options(self) -> dict:
        """Keyword arguments of `problems.spec.transcribe` beyond the penalty form (code generation)."""
        return {}

    def problem(self, spec, integrator, dt: float) -> Problem:
        """The task as this plug-in takes it: transcribed once (N computed once), with the shared guess."""
        from problems.spec import horizon_steps, initial_guess, transcribe

        if self.transcription == "native":
            from types import SimpleNamespace

            # a path guess is tracked through the task's dynamics rows: the native solver gets the same
            # guess as the others, from a transcription made for it alone
            layout = (transcribe(spec, integrator, dt) if spec.guess_path is not None
                      else SimpleNamespace(x0=np.asarray(spec.x0, float), N=horizon_steps(spec.T, dt)))
            return Problem(None, *initial_guess(spec, layout), spec, float(dt), integrator.name)
        kw = dict(self.transcribe_options())
        if self.transcription == "penalty":
            kw.update(hard_as_penalty=True, penalty_weight=self.opt.penalty_weight)
        ocp = transcribe(spec, integrator, dt, **kw)
        return Problem(ocp, *initial_guess(spec, ocp), spec, float(dt), integrator.name)

    @abstractmethod
    def prepare(self, problem: Problem, callback: Callable[[dict], None] | None = None) -> None:
        """Everything before the first iteration (untimed); ``callback(entry)`` is then called once per
        iteration with the trace entry."""

    @abstractmethod
    def run(self) -> None:
        """The solve (timed by the harness). A solver exception is caught here and becomes the result's
        ``error`` status."""

    @abstractmethod
    def result(self) -> Result:
        """The solution of the last `run`."""

    def solve_problem(self, spec, integrator, dt: float, callback=None) -> Result:
        """The harness's sequence: check, transcribe, prepare (untimed), run (timed), result."""
        self.check_integrator(integrator)
        problem = self.problem(spec, integrator, dt)
        with first_prepare(self.name):
            self.prepare(problem, callback)
        t0 = time.perf_counter()
        self.run()
        elapsed = time.perf_counter() - t0
        res = self.result()
        res.timings["solve"] = elapsed
        return res


#: the solvers whose first `Solver.prepare` this process has made
_PREPARED: set[str] = set()
#: a first prepare longer than this (seconds) says what took the time
FIRST_PREPARE_NOTICE_S = 10.0


@contextmanager
def first_prepare(solver: str):
    """A process's first prepare of ``solver`` holds a lock that the first prepares of the other processes
    sharing its numba cache wait for.
    That prepare compiles the solver's numba loops, or loads them from numba's disk cache: two sweep workers
    starting together on a fresh checkout would otherwise both compile them (about a minute each for IDDP's
    filter loop); the second now loads the first one's. Later prepares take no lock."""
    if solver in _PREPARED:
        yield
        return
    from problems import codegen

    t0 = time.perf_counter()
    with codegen.exclusive(codegen.lock_path(codegen.DEFAULT_CACHE, f"first-prepare-{solver}-{_numba_cache_id()}")):
        yield
    _PREPARED.add(solver)
    elapsed = time.perf_counter() - t0
    if elapsed > FIRST_PREPARE_NOTICE_S:  # a fresh checkout's first run compiles silently otherwise
        print(f"[prepare] the first {solver} solve of this process took {elapsed:.0f} s to prepare: compiling its "
              f"numba loops (cached for later runs of these sources: solvers/numba_cache.py), C builds "
              f"([codegen] lines), or waiting for another process doing so", file=sys.stderr, flush=True)


def _numba_cache_id() -> str:
    """Which numba cache this checkout's loops load (``NUMBA_CACHE_DIR``, which `solvers/numba_cache.py` sets to a
    directory keyed on the solver sources): only processes sharing that cache wait for one another's first
    prepare; another checkout, or another version of the sources, compiles its own."""
    from solvers import numba_cache

    return hashlib.sha256(str(numba_cache.cache_dir()).encode()).hexdigest()[:12]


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
