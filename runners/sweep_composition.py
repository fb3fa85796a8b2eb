"""One Hydra composition per group choice in a sweep worker, not one per job.

Hydra's launchers compose every job's configuration from the files (`load_sweep_config`): the
defaults tree, ~20 YAML files parsed, merged and resolved, ~0.13 s a job here (measured) — for ``make tables``
(about 800 runs) some 100 core-seconds, more than all the IPOPT and FATROP solves together.
The jobs of a sweep differ mostly in plain values (``dt=0.02``, ``seed=3``: keys that are no config
group), which the composition applies last, as assignments on the composed tree
(`ConfigLoaderImpl._apply_overrides_to_config`). So a job whose overrides differ from an earlier
job's only in such values gets a copy of that job's composed configuration with its own values
assigned the same way, and its own ``hydra.overrides.task`` and ``hydra.job.override_dirname``
(the only other fields the composition derives from the overrides).

Anything else — a group choice (``method=…``, ``protocol=…``), an append ``+key=…``, a deletion,
a sweep or a Hydra override — is part of the memo key, so such a job is composed by Hydra; the first
job of every worker process is, too. Configuration files do not change during a sweep; the config
name, the search path and the master configuration's Hydra overrides are in the key as well.
`tests/runners/test_sweep_composition.py` checks, on the suite's own sweeps, that both ways give the
same configuration, node for node.
"""
from __future__ import annotations

import copy
from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf, open_dict

_MEMO: dict[tuple, tuple[DictConfig, list[str]]] = {}
_INSTALLED = {"original": None}


def _plain_values(loader, parsed) -> list:
    """The overrides of ``parsed`` that are plain value assignments (the others go into the memo key)."""
    from hydra.core.override_parser.types import OverrideType, ValueType

    plain = []
    for o in parsed:
        if (o.type == OverrideType.CHANGE and o.package is None and not o.is_hydra_override()
                and o.value_type == ValueType.ELEMENT and not loader.repository.group_exists(o.key_or_group)):
            plain.append(o)
    return plain


def _key(loader, master: DictConfig, parsed, plain) -> tuple:
    plain_ids = {id(o) for o in plain}
    search_path = tuple((e.provider, e.path) for e in loader.get_search_path().get_path())
    return (str(master.hydra.job.config_name), search_path,
            tuple(OmegaConf.to_container(master.hydra.overrides.hydra)),
            tuple(o.input_line if id(o) not in plain_ids else f"{o.key_or_group}=…" for o in parsed))


def load_sweep_config(loader, master_config: DictConfig, sweep_overrides: Sequence[str]) -> DictConfig:
    """`ConfigLoaderImpl.load_sweep_config`, from a memo when only plain values differ (module docstring)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra._internal.config_loader_impl import get_overrides_dirname

    original = _INSTALLED["original"]
    parsed = OverridesParser.create().parse_overrides(list(sweep_overrides))
    plain = _plain_values(loader, parsed)
    key = _key(loader, master_config, parsed, plain)
    if key not in _MEMO:
        cfg = original(loader, master_config, list(sweep_overrides))
        _MEMO[key] = copy.deepcopy(cfg)
        return cfg
    cfg = copy.deepcopy(_MEMO[key])
    # the composition's last step, for this job's values (as `_apply_overrides_to_config` does a change)
    for o in plain:
        OmegaConf.update(cfg, o.key_or_group, o.value(), merge=True)
    job = cfg.hydra.job.config.override_dirname
    with open_dict(cfg.hydra):
        cfg.hydra.overrides.task = [o.input_line for o in parsed if not o.is_hydra_override()]
        cfg.hydra.job.override_dirname = get_overrides_dirname(
            overrides=[o for o in parsed if not o.is_hydra_override()], kv_sep=job.kv_sep,
            item_sep=job.item_sep, exclude_keys=job.exclude_keys)
    OmegaConf.copy_cache(from_config=master_config, to_config=cfg)
    return cfg


def install() -> None:
    """Route this process's `ConfigLoaderImpl.load_sweep_config` through the memo (idempotent)."""
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    if _INSTALLED["original"] is None:
        _INSTALLED["original"] = ConfigLoaderImpl.load_sweep_config
        ConfigLoaderImpl.load_sweep_config = load_sweep_config


def uninstall() -> None:
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    if _INSTALLED["original"] is not None:
        ConfigLoaderImpl.load_sweep_config = _INSTALLED["original"]
        _INSTALLED["original"] = None
    _MEMO.clear()
