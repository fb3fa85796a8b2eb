"""Hydra's per-job restore of its global state in a sweep worker, without rescanning the plugins.

Hydra's joblib launcher ships the submitting process's singletons to every job and restores them
with `hydra.core.singleton.Singleton.set_state`. The plugin registry is left out of the shipped state
(it does not pickle), so each `set_state` builds it again: it imports and scans every module
of ``hydra._internal.core_plugins`` and ``hydra_plugins``, 34 ms a job here (py-spy on the 400 runs of
``+experiment=peers``: 3.3 % of the workers' samples, about 15 s of ``make tables``). The installed
plugins cannot change while a worker process runs, so the registry this process built at its first job
is the one a rescan would build. `set_state_keeping_plugins` restores everything else exactly as
Hydra does (the singletons, then a fresh copy of the OmegaConf resolvers) and keeps that registry.
`install` is called by the first job of each worker (`runners.solve.run_job`), as
`runners.sweep_composition.install` is; `tests/runners/test_hydra_state.py` checks the two restores
leave the same state.
"""
from __future__ import annotations

from copy import deepcopy
from typing import Any

_INSTALLED: dict[str, Any] = {"original": None}


def set_state_keeping_plugins(state: Any) -> None:
    """`Singleton.set_state`, with this process's plugin registry kept instead of scanned again."""
    from hydra._internal.sources_registry import SourcesRegistry
    from hydra.core.plugins import Plugins
    from hydra.core.singleton import Singleton
    from hydra.plugins.config_source import ConfigSource
    from omegaconf.basecontainer import BaseContainer

    plugins = Singleton._instances.get(Plugins)
    Singleton._instances = state["instances"]
    if plugins is None:
        Plugins.instance()  # this process's first restore: discover the plugins, as Hydra does
    else:
        Singleton._instances[Plugins] = plugins
        # what the scan does besides building the registry (`Plugins._register`): the config sources
        # into the sources registry (the shipped one, or a new one), where an existing scheme is kept
        sources = SourcesRegistry.instance()
        for source in plugins.plugin_type_to_subclass_list.get(ConfigSource, []):
            sources.register(source)
    BaseContainer._resolvers = deepcopy(state["omegaconf_resolvers"])


def install() -> None:
    """Route this process's `Singleton.set_state` through `set_state_keeping_plugins` (idempotent)."""
    from hydra.core.singleton import Singleton

    if _INSTALLED["original"] is None:
        _INSTALLED["original"] = Singleton.set_state
        Singleton.set_state = staticmethod(set_state_keeping_plugins)


def uninstall() -> None:
    from hydra.core.singleton import Singleton

    if _INSTALLED["original"] is not None:
        Singleton.set_state = staticmethod(_INSTALLED["original"])
        _INSTALLED["original"] = None
