"""The memoized sweep composition (`runners.sweep_composition`) gives, job for job, the configuration
Hydra composes from the files: every node, the Hydra node included, on the suite's own sweeps."""
from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from runners import sweep_composition

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

# job override lists as the basic sweeper writes them: the command line's, then the swept values
SWEEPS = {
    "peers": [["+experiment=peers", f"method={m}", f"dt={dt}", f"seed={s}"]
              for m, dt, s in itertools.product(["ipopt_euler", "fatrop_variational"], [0.01, 0.1], [0, 7])],
    "limits": [["+experiment=limits", "records_dir=/tmp/r", "protocol=limited", f"method={m}", f"dt={dt}", f"seed={s}"]
               for m, dt, s in itertools.product(["iddp_feasible_euler", "croco_euler"], [0.02, 0.05], [3, 9])],
    "workspace_ik": [["+experiment=peers", "protocol=workspace", "problem.initial_guess=waypoint_ik",
                      "method=ipopt_euler", f"dt={dt}", f"seed={s}"] for dt, s in itertools.product([0.05, 0.1], [1, 2])],
    "solver_option": [["+experiment=table1", "method=iddp_euler", f"solver.mu_init={mu}", f"seed={s}"]
                      for mu, s in itertools.product([10.0, 1000], [0, 1])],
}


@pytest.fixture(scope="module")
def hydra():
    from hydra._internal.hydra import Hydra
    from hydra._internal.utils import create_config_search_path
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    GlobalHydra.instance().clear()
    h = Hydra.create_main_hydra2(task_name="solve", config_search_path=create_config_search_path(str(CONFIGS)))
    master = h.compose_config("config", overrides=["hydra.sweep.dir=/tmp/sweep"], run_mode=RunMode.MULTIRUN,
                              with_log_configuration=False)
    yield h.config_loader, master
    GlobalHydra.instance().clear()


@pytest.mark.parametrize("sweep", sorted(SWEEPS))
def test_memoized_composition_is_hydras(hydra, sweep):
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    loader, master = hydra
    jobs = SWEEPS[sweep]
    reference = [OmegaConf.to_container(ConfigLoaderImpl.load_sweep_config(loader, master, job)) for job in jobs]
    sweep_composition.install()
    try:
        composed = [ConfigLoaderImpl.load_sweep_config(loader, master, job) for job in jobs]
        memo_size = len(sweep_composition._MEMO)
    finally:
        sweep_composition.uninstall()
    for job, ref, cfg in zip(jobs, reference, composed):
        got = OmegaConf.to_container(cfg)
        for part in ("hydra", "problem", "solver", "integrator"):  # the runtime's own paths, then the rest
            assert got.pop(part) == ref.pop(part), (job, part)
        assert got == ref, job
        assert OmegaConf.is_struct(cfg)
    # the memo composed once per group choice (plain values differ only): fewer compositions than jobs
    n_groups = len({tuple(o for o in job if o.split("=")[0] not in ("dt", "seed", "solver.mu_init")) for job in jobs})
    assert memo_size == n_groups < len(jobs)


def test_a_group_choice_is_never_served_from_the_memo(hydra):
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    loader, master = hydra
    sweep_composition.install()
    try:
        a = ConfigLoaderImpl.load_sweep_config(loader, master, ["method=iddp_euler", "dt=0.1"])
        b = ConfigLoaderImpl.load_sweep_config(loader, master, ["method=ipopt_euler", "dt=0.1"])
    finally:
        sweep_composition.uninstall()
    assert a.solver._target_ != b.solver._target_
    assert b.hydra.runtime.choices.solver == "ipopt"


def test_the_memo_serves_a_new_loader_of_the_same_search_path(hydra):
    """Sweep workers unpickle a new config loader for every job: the memo key is the search path's
    content, not the loader object."""
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    from hydra._internal.utils import create_config_search_path

    loader, master = hydra
    other = ConfigLoaderImpl(config_search_path=create_config_search_path(str(CONFIGS)))
    sweep_composition.install()
    try:
        ConfigLoaderImpl.load_sweep_config(loader, master, ["method=iddp_euler", "seed=1"])
        ConfigLoaderImpl.load_sweep_config(other, master, ["method=iddp_euler", "seed=2"])
        assert len(sweep_composition._MEMO) == 1
    finally:
        sweep_composition.uninstall()
