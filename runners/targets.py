"""The ``_target_`` allowlist: which callables a configuration may name.

A configuration (a YAML file, an experiment, a command-line override, a record's
``options``) may only instantiate callables *defined* in the suite's own packages
(`SUITE_PACKAGES`); under ``hydra.*`` (launcher, sweeper, callbacks) Hydra's own plugins
(`HYDRA_PACKAGES`) are allowed too. Anything else is refused by name, before its module is
imported, so ``integrator._target_=subprocess.run`` runs nothing and imports nothing.

A name that passes is then located (importing a module of the suite only) and the object
found must itself be defined there: ``runners.solve.shutil.rmtree`` names a suite module
but resolves to ``shutil.rmtree`` and is refused.

Extra packages (your own plug-ins outside the suite, the tests' plug-ins) are allowed only
from the environment, ``IDDP_BENCH_EXTRA_TARGETS=pkg1,pkg2``, read once when this module is
imported: a configuration cannot widen the list (``hydra.job.env_set`` of that variable is
refused too).
"""
from __future__ import annotations

import contextlib
import os
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

SUITE_PACKAGES = ("problems", "integrators", "solvers", "runners")
#: Hydra's launcher / sweeper plugins and its bundled callbacks (allowed under ``hydra.*`` only)
HYDRA_PACKAGES = ("hydra_plugins", "hydra._internal.core_plugins", "hydra.experimental.callbacks")
EXTRA_ENV = "IDDP_BENCH_EXTRA_TARGETS"
#: read once, at import (before Hydra applies ``hydra.job.env_set`` to a job)
EXTRA_PACKAGES = tuple(p.strip() for p in os.environ.get(EXTRA_ENV, "").split(",") if p.strip())

_DOTTED = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)+")


class TargetNotAllowed(ValueError):
    """A ``_target_`` outside the allowlist, or one that cannot be located."""


def _within(name: str, packages: Sequence[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


def allowed_packages(key: str) -> tuple[str, ...]:
    """Packages whose callables the config key ``key`` (``integrator._target_``…) may name."""
    hydra_key = key == "hydra" or key.startswith("hydra.")
    return SUITE_PACKAGES + EXTRA_PACKAGES + (HYDRA_PACKAGES if hydra_key else ())


def check_name(key: str, name: Any) -> str:
    """Refuse ``name`` (the value of config key ``key``) unless it lies in an allowed package;
    nothing is imported."""
    allowed = allowed_packages(key)
    if not isinstance(name, str) or not _DOTTED.fullmatch(name):
        raise TargetNotAllowed(f"{key} must be a dotted name module.callable in one of the packages "
                               f"{list(allowed)}, got {name!r}")
    if not _within(name, allowed):
        raise TargetNotAllowed(
            f"{key}={name} is not allowed (refused before importing it): a _target_ may only name a callable "
            f"of the packages {list(allowed)}"
            + ("" if key.startswith("hydra.") else " (Hydra's own plugins under hydra.* only)")
            + f"; packages of your own: {EXTRA_ENV}=pkg in the environment")
    return name


def iter_targets(node: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """``(key, value)`` of every ``_target_`` in a config tree, nested ones included (dicts and
    lists, as Hydra's recursive instantiation walks them). A ``_target_`` whose value cannot
    be resolved yields the exception instead of a value."""
    join = (lambda k: f"{path}.{k}" if path else str(k))
    if isinstance(node, DictConfig):
        if node._is_missing() or node._is_none():
            return
        for k in node.keys():
            child = node._get_node(k)
            if OmegaConf.is_missing(node, k):
                continue
            try:
                value = node[k]  # resolves interpolations: ${...} cannot hide a target
            except Exception as exc:  # noqa: BLE001 — an unresolvable target is refused below
                if k == "_target_":
                    yield join(k), exc
                continue
            if k == "_target_":
                yield join(k), value
            elif isinstance(child, (DictConfig, ListConfig)) or isinstance(value, (DictConfig, ListConfig)):
                yield from iter_targets(value, join(k))
    elif isinstance(node, ListConfig):
        if node._is_missing() or node._is_none():
            return
        for i in range(len(node)):
            try:
                value = node[i]
            except Exception:  # noqa: BLE001
                continue
            yield from iter_targets(value, f"{path}[{i}]")
    elif isinstance(node, Mapping):
        for k, value in node.items():
            if k == "_target_":
                yield join(k), value
            else:
                yield from iter_targets(value, join(k))
    elif isinstance(node, (list, tuple)):
        for i, value in enumerate(node):
            yield from iter_targets(value, f"{path}[{i}]")


def check_config(cfg: Any, path: str = "") -> None:
    """Refuse a config tree naming any ``_target_`` outside the allowlist (by name only)."""
    for key, value in iter_targets(cfg, path):
        if isinstance(value, Exception):
            raise TargetNotAllowed(f"{key} cannot be resolved ({type(value).__name__}: {value}); refused")
        check_name(key, value)
    env_set = OmegaConf.select(cfg, "hydra.job.env_set") if isinstance(cfg, DictConfig) and not path else None
    if env_set and EXTRA_ENV in env_set:
        raise TargetNotAllowed(f"hydra.job.env_set.{EXTRA_ENV} is not allowed: the _target_ allowlist can only be "
                               "widened from the environment of the calling shell")


def locate(key: str, name: Any):
    """The object ``name`` names, after the name check; it must be defined in an allowed package."""
    from hydra._internal.utils import _locate

    check_name(key, name)
    try:
        obj = _locate(name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise TargetNotAllowed(f"{key}={name}: Error locating target: {exc}") from None
    module = getattr(obj, "__module__", None) or ""
    if not _within(module, allowed_packages(key)):
        raise TargetNotAllowed(f"{key}={name} resolves to {module}.{getattr(obj, '__qualname__', '?')}, defined "
                               f"outside the allowed packages {list(allowed_packages(key))}; refused")
    return obj


def instantiate(cfg: Any, key: str, **kwargs):
    """`hydra.utils.instantiate` after checking every (nested) ``_target_`` of ``cfg``;
    ``key`` is the config key of ``cfg`` (``solver``, ``options.problem``…), for the messages."""
    from hydra.utils import instantiate as hydra_instantiate

    for sub_key, value in iter_targets(cfg, key):
        if isinstance(value, Exception):
            raise TargetNotAllowed(f"{sub_key} cannot be resolved ({type(value).__name__}: {value}); refused")
        locate(sub_key, value)
    return hydra_instantiate(cfg, **kwargs)


@contextlib.contextmanager
def hydra_guard():
    """For a Hydra app's ``__main__``: the composed configuration is checked right after
    composition, before Hydra instantiates its callbacks, sweeper or launcher. A refused
    target or a composition error (an unknown group option, a bad override) prints
    ``config error: …`` and exits 2."""
    from hydra._internal.hydra import Hydra
    from hydra.errors import ConfigCompositionException, MissingConfigException, OverrideParseException

    original = Hydra.compose_config

    def compose_config(self, *args, **kwargs):
        try:
            cfg = original(self, *args, **kwargs)
            check_config(cfg)
        except (TargetNotAllowed, ConfigCompositionException, MissingConfigException, OverrideParseException) as e:
            print(f"config error: {e}", file=sys.stderr, flush=True)
            raise SystemExit(2) from None
        return cfg

    Hydra.compose_config = compose_config
    try:
        yield
    finally:
        Hydra.compose_config = original
