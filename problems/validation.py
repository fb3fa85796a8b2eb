"""Checks of option values shared by the plug-ins (tasks, integrators, solvers).

Each check raises ``ValueError("<key> must be <what is allowed>, got <value>")`` naming the
config key (``solver.mu_init``, ``problem.q0``…); the runner turns it into a configuration
error (exit 2) before anything is built or solved.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np


def _is_real(x: Any) -> bool:
    return isinstance(x, Real) and not isinstance(x, bool)


def _range_text(gt, ge, lt, le) -> str:
    lo = f"({gt:g}" if gt is not None else (f"[{ge:g}" if ge is not None else None)
    hi = f"{lt:g})" if lt is not None else (f"{le:g}]" if le is not None else None)
    if lo and hi:
        return f" in {lo}, {hi}"
    if lo:
        return f" {'>' if gt is not None else '>='} {lo[1:]}"
    if hi:
        return f" {'<' if lt is not None else '<='} {hi[:-1]}"
    return ""


def real(key: str, value: Any, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
         le: float | None = None, none: bool = False) -> float | None:
    """A finite number within the given bounds (``none``: null also allowed)."""
    if value is None and none:
        return None
    ok = _is_real(value) and math.isfinite(value)
    ok = ok and (gt is None or value > gt) and (ge is None or value >= ge)
    ok = ok and (lt is None or value < lt) and (le is None or value <= le)
    if not ok:
        what = "a finite number" + _range_text(gt, ge, lt, le) + (" or null" if none else "")
        raise ValueError(f"{key} must be {what}, got {value!r}")
    return float(value)


def integer(key: str, value: Any, *, ge: int | None = None, le: int | None = None) -> int:
    """An integer (not a bool, not 2.0) within the given bounds."""
    ok = isinstance(value, Integral) and not isinstance(value, bool)
    ok = ok and (ge is None or value >= ge) and (le is None or value <= le)
    if not ok:
        raise ValueError(f"{key} must be an integer{_range_text(None, ge, None, le)}, got {value!r}")
    return int(value)


def boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{key} must be true or false, got {value!r}")
    return value


def optional_path(key: str, value: Any) -> str | None:
    if value is not None and not isinstance(value, str):
        raise ValueError(f"{key} must be a path (string) or null, got {value!r}")
    return value


def choice(key: str, value: Any, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ValueError(f"{key} must be one of {list(choices)}, got {value!r}")
    return value


def mapping(key: str, value: Any) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{key} must be a mapping {{name: value}}, got {value!r}")
    return dict(value)


def vector(key: str, value: Any, size: int | None = None, why: str = "") -> np.ndarray:
    """A list of ``size`` finite numbers (``why`` says where ``size`` comes from)."""
    entries = f"{size} " if size is not None else ""
    what = f"a list of {entries}finite numbers{f' ({why})' if why else ''}"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{key} must be {what}, got {value!r}")
    if not all(_is_real(v) and math.isfinite(v) for v in value):
        raise ValueError(f"{key} must be {what}, got {list(value)!r}")
    if size is not None and len(value) != size:
        raise ValueError(f"{key} must have {size} entries{f' ({why})' if why else ''}, got {len(value)}: {list(value)!r}")
    return np.asarray(value, float)


def increasing_times(key: str, value: Any, n: int, T: float) -> list[float]:
    """``n`` times with ``0 < t₁ < … < tₙ < T``."""
    times = vector(key, value, n, f"times in (0, T) [s]")
    if not (times[0] > 0 and np.all(np.diff(times) > 0) and times[-1] < T):
        raise ValueError(f"{key} must satisfy 0 < {' < '.join(f't{i}' for i in range(n))} < T={T:g}, "
                         f"got {times.tolist()}")
    return times.tolist()


def task_common(T: Any, tolerance: Any, **weights: Any) -> None:
    """The keys every task has: horizon ``problem.T`` > 0, ``problem.tolerance`` > 0 and cost
    weights >= 0 (0 switches a term off)."""
    real("problem.T", T, gt=0)
    real("problem.tolerance", tolerance, gt=0)
    for name, w in weights.items():
        real(f"problem.{name}", w, ge=0)
