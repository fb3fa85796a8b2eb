"""Solve one configuration and write its record.

    python -m runners.solve problem=ur5_waypoints integrator=euler solver=iddp dt=0.05 seed=3
    python -m runners.solve -m problem=ur5_waypoints seed=0,1 dt=0.05,0.1     # a sweep

Steps: validate the configuration (exit 2 with a message naming the bad key; in a
sweep the other runs go on and the sweep exits 2 at the end, listing the rejected ones),
build problem / integrator / solver from their ``_target_``, look the record up
in the cache (``records_dir/<key>.json``; reused unless its status is ``error``
or ``force=true``), time the solve call alone, score the returned trajectory
with `runners.metrics.evaluate`, and write ``record.json`` (+ ``trajectory.npz``)
atomically into the Hydra run directory and the records cache. A solver that
raises still produces a record (``status: error``); a single run then exits 1, a
sweep goes on. Only callables of the suite's packages may be named by ``_target_``
(`runners.targets`; refused by name before import, exit 2).

Optional physical check and visualization (``replay=mujoco``, ``viz=rerun``):
``replay=mujoco`` plays the solution back in MuJoCo at 1 ms (`runners.physics.replay`), with the
solver's feedback gains and feedforward-only, and adds both metric sets to the record under
``replay``; a cached record without them is recomputed (the gains are not cached).
``viz=rerun`` writes ``trajectory.rrd`` next to the record in the run directory
(`runners.physics.rerun_log`; open it with ``python -m runners.physics.view <run dir>``). A failure of either
is reported in the record / on stderr and never turns the run into an error.
"""
from __future__ import annotations

import math
import shutil
import sys
import time
import traceback
from numbers import Real
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from omegaconf import DictConfig, OmegaConf

from runners import hydra_state, records, sweep_composition, targets
from runners.metrics import evaluate
from runners.progress import REJECTED_FILE
from runners.sweep_validation import covering_validation

#: top-level keys that change how a run is executed or reported, not what is computed
_RUNTIME_KEYS = {"problem", "integrator", "solver", "method", "experiment", "dt", "seed", "force", "records_dir",
                 "verbose", "print_every", "replay", "viz", "max_stages"}
#: allowed values of the optional post-processing keys
REPLAY_CHOICES, VIZ_CHOICES = ("none", "mujoco"), ("none", "rerun")


class ConfigError(Exception):
    """Bad user input: reported on stderr, exit status 2."""


# -- validation -----------------------------------------------------------------------------------

def _is_number(x) -> bool:
    return isinstance(x, Real) and not isinstance(x, bool)


def _validate_scalars(cfg: DictConfig) -> tuple[float, int]:
    dt, seed = cfg.get("dt"), cfg.get("seed")
    if not _is_number(dt) or not math.isfinite(dt) or dt <= 0:
        raise ConfigError(f"dt must be a number > 0 (the integration time step in seconds), got {dt!r}")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ConfigError(f"seed must be an integer (e.g. seed=3), got {seed!r} ({type(seed).__name__})")
    pe = cfg.get("print_every")
    if not isinstance(pe, int) or isinstance(pe, bool) or pe < 1:
        raise ConfigError(f"print_every must be an integer >= 1, got {pe!r}")
    for key in ("verbose", "force"):
        if not isinstance(cfg.get(key), bool):
            raise ConfigError(f"{key} must be true or false, got {cfg.get(key)!r}")
    for key, allowed in (("replay", REPLAY_CHOICES), ("viz", VIZ_CHOICES)):
        if _choice(cfg, key) not in allowed:
            raise ConfigError(f"{key} must be one of {list(allowed)}, got {cfg.get(key)!r}")
    rd = cfg.get("records_dir")
    if not isinstance(rd, str) or not rd.strip():
        raise ConfigError(f"records_dir must be a directory path (a non-empty string), got {rd!r}")
    ms = cfg.get("max_stages")
    if not isinstance(ms, int) or isinstance(ms, bool) or ms < 1:
        raise ConfigError(f"max_stages must be an integer >= 1 (the ceiling on N = problem.T/dt), got {ms!r}")
    return float(dt), int(seed)


def _choice(cfg: DictConfig, key: str) -> str:
    """``replay`` / ``viz`` value (absent or null = ``none``)."""
    value = cfg.get(key)
    return "none" if value is None else str(value)


def _check_horizon(T, dt: float, max_stages: int) -> int:
    """N = T/dt: ``problem.T`` a number > 0, a whole multiple of ``dt``, N within ``max_stages``."""
    from problems.spec import horizon_steps
    from problems.validation import real

    try:
        T = real("problem.T", T, gt=0)
    except ValueError as e:
        raise ConfigError(f"{e} (the horizon in seconds)") from None
    if T / dt > max_stages + 0.5:
        raise ConfigError(f"dt={dt:g} with problem.T={T:g} gives N = T/dt = {T / dt:.6g} stages, above the ceiling "
                          f"max_stages={max_stages}: allowed dt >= T/max_stages = {T / max_stages:g} "
                          f"(or raise max_stages)")
    try:
        return horizon_steps(T, dt)
    except ValueError:
        examples = ", ".join(f"{T / n:g}" for n in (10, 20, 50, 100))
        raise ConfigError(f"dt={dt:g} does not divide the problem horizon problem.T={T:g} "
                          f"(T/dt = {T / dt:.6g} must be a whole number); allowed: dt = T/n, e.g. {examples}") from None


def _check_grid(spec, dt: float) -> None:
    """Every timed term (waypoints…) must fall on the grid of ``dt``."""
    for term in spec.terms:
        try:
            spec.stages_of(term, dt)
        except ValueError as e:
            raise ConfigError(f"dt={dt:g}: {e} (see the problem's *_times keys)") from None


def _build(group: str, cfg: DictConfig, choice: str, **kwargs):
    """Instantiate one plug-in. A ``_target_`` outside the allowlist (runners/targets.py) or one
    that cannot be located, or a bad option (ValueError/TypeError/KeyError from the constructor,
    where each plug-in validates its options) is a ConfigError; anything else (a missing
    optional library, a failed instance generation) propagates and becomes an error record."""
    try:
        return targets.instantiate(cfg[group], group, **kwargs)
    except targets.TargetNotAllowed as e:
        raise ConfigError(str(e)) from None
    except InstantiationException as e:
        cause = e.__cause__
        if isinstance(cause, (ValueError, TypeError, KeyError)):  # the plug-in's own message names the key
            raise ConfigError(f"{group}={choice}: {cause}") from None
        if cause is None or "Error locating target" in str(e):
            raise ConfigError(f"invalid {group} configuration ({group}={choice}): {e}") from None
        raise


# -- helpers ------------------------------------------------------------------------------------

def _f(x, fmt=".3e") -> str:
    return "nan" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _extra_overrides(task_overrides) -> dict[str, str]:
    """User overrides other than the axes (``solver.max_iter=3`` …), for the run name."""
    out = {}
    for ov in task_overrides:
        key, _, value = ov.lstrip("+~").partition("=")
        if key.startswith("hydra.") or key in _RUNTIME_KEYS:
            continue
        out[key] = value
    return out


def _trace_entry(entry: dict) -> dict:
    e = dict(entry)
    for k in records.TRACE_KEYS:
        e.setdefault(k, None)
    return records.to_jsonable(e)


def _error_message(exc: BaseException, lines: int = 15) -> str:
    tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
    tail = "".join(tb).rstrip().splitlines()[-lines:]
    return f"{type(exc).__name__}: {exc}\n" + "\n".join(tail)


def _summary(rec: dict, cached: bool = False) -> str:
    return (f"[{'cached' if cached else 'done'}] {rec['run_name']}: status={rec['status']} success={rec['success']} "
            f"iters={rec['iterations']} cost={_f(rec['cost'])} max_cv={_f(rec['max_constraint_violation'], '.2e')} "
            f"dyn={_f(rec['max_dynamics_defect'], '.2e')} wall={_f(rec['wall_time_s'], '.3f')}s")


# -- the run --------------------------------------------------------------------------------------

def run(cfg: DictConfig) -> dict:
    """Validate, solve (or reuse the cached record), write the record; return it."""
    hc = HydraConfig.get()
    try:  # every _target_, nested ones included, by name before anything is imported
        targets.check_config(cfg)
    except targets.TargetNotAllowed as e:
        raise ConfigError(str(e)) from None
    dt, seed = _validate_scalars(cfg)
    max_stages = int(cfg.max_stages)
    choices = {g: str(hc.runtime.choices.get(g)) for g in ("problem", "integrator", "solver")}
    N = _check_horizon(cfg.problem.T, dt, max_stages) if "T" in cfg.problem else None  # before building the robot
    options = {g: OmegaConf.to_container(cfg[g], resolve=True) for g in ("problem", "integrator", "solver")}
    name = records.run_name(choices["problem"], choices["integrator"], choices["solver"], dt, seed,
                            _extra_overrides(hc.overrides.task))
    run_dir = Path(hc.runtime.output_dir)
    cache_dir = Path(str(cfg.records_dir))
    rec = {"run_name": name, "constraint_errors": {}, **dict.fromkeys(records.NUMERIC_METRICS), "trace": [],
           "iterations": 0}

    def config() -> dict:
        return {**choices, "dt": dt, "seed": seed, "N": N, "options": options}

    def lookup(key: str) -> dict | None:
        """The cached record of ``key`` if it can be reused (not an error, has what this run asks for)."""
        cached_json = cache_dir / f"{key}.json"
        if cfg.force or not cached_json.exists():
            return None
        try:
            cached = records.read_record(cached_json)
        except records.RecordError as e:
            print(f"[warning] ignoring invalid cached record: {e}", file=sys.stderr)
            return None
        if cached["status"] == "error":
            return None
        if _choice(cfg, "replay") != "none" and "replay" not in cached:
            print("cached record has no replay metrics: solving again (replay needs the feedback gains)")
            return None
        return cached

    def serve(cached: dict, spec=None) -> dict:
        cached_json, cached_npz = cache_dir / f"{cached['key']}.json", cache_dir / f"{cached['key']}.npz"
        print(f"cached: {cached_json}")
        run_dir.mkdir(parents=True, exist_ok=True)
        try:  # no exists() check first: a concurrent writer may replace the file in between
            shutil.copyfile(cached_npz, run_dir / "trajectory.npz")
        except FileNotFoundError:
            pass
        records.write_record(run_dir / "record.json", cached)
        print(_summary(cached, cached=True))
        if spec is not None and _choice(cfg, "viz") == "rerun" and cached_npz.exists():
            with np.load(cached_npz) as z:
                _visualize(spec, dt, cached, z["xs"], z["us"], run_dir)
        return cached

    def build_failed(exc: Exception) -> dict:
        """e.g. a solver library missing: record it, keep the sweep going"""
        rec.update(key=records.record_key(config()), config=config(), status="error", success=False,
                   solver_converged=False, message="building the run failed: " + _error_message(exc))
        return _finish(rec, None, cache_dir, run_dir)

    # the plug-ins validate their options when constructed (cheap: no robot, no CasADi), so a
    # bad option is refused before the cache is consulted and before any robot is loaded
    try:
        integrator = _build("integrator", cfg, choices["integrator"])
        solver = _build("solver", cfg, choices["solver"])
        try:
            solver.check_integrator(integrator)
        except ValueError as e:
            raise ConfigError(f"solver={choices['solver']} with integrator={choices['integrator']}: {e}") from None
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001
        return build_failed(exc)

    # a cache hit needs no robot, no CasADi: answer it before building the problem (a cached
    # sweep then costs a config composition per run); `viz` needs the problem, so it waits
    if N is not None and _choice(cfg, "viz") != "rerun":
        cached = lookup(records.record_key(config()))
        if cached is not None:
            return serve(cached)

    try:
        spec = _build("problem", cfg, choices["problem"], seed=seed)  # the task validates its options first
        N = _check_horizon(spec.T, dt, max_stages)
        _check_grid(spec, dt)
        try:
            spec.check_integrator(integrator)
            integrator.check_problem(spec)
        except ValueError as e:
            raise ConfigError(f"problem={choices['problem']} with integrator={choices['integrator']}: {e}") from None
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001
        return build_failed(exc)

    rec.update(config=config(), key=records.record_key(config()))
    cached = lookup(rec["key"])
    if cached is not None:
        return serve(cached, spec)

    verbose, every = bool(cfg.verbose), int(cfg.print_every)
    partial: list[dict] = []

    def progress(entry: dict) -> None:
        partial.append(entry)
        it = entry.get("iter", len(partial) - 1)
        if verbose and it % every == 0:
            print(f"[{choices['solver']}] it={it:4d} cost={_f(entry.get('cost'))} "
                  f"primal={_f(entry.get('primal_residual'), '.2e')} dual={_f(entry.get('dual_residual'), '.2e')} "
                  f"mu={_f(entry.get('mu'), '.1e')} alpha={_f(entry.get('alpha'), '.3g')}", flush=True)

    result = None
    t0 = time.perf_counter()
    try:
        result = solver.solve_problem(spec, integrator, dt, callback=progress)
        wall = time.perf_counter() - t0
    except Exception as exc:  # noqa: BLE001 — a crashed solve is a record, not a dead sweep
        wall = time.perf_counter() - t0
        rec.update(status="error", success=False, solver_converged=False, iterations=len(partial),
                   trace=[_trace_entry(e) for e in partial], message=_error_message(exc))
    if result is not None:
        rec.update(status=result.status, solver_converged=result.solver_converged, iterations=int(result.iterations),
                   trace=[_trace_entry(e) for e in result.trace], message=str(result.message or ""))
        try:
            metrics = evaluate(spec, integrator, dt, result)
            metrics.pop("N", None)
            rec.update(metrics)
        except Exception as exc:  # noqa: BLE001 — a malformed result is recorded too
            rec.update(status="error", success=False,
                       message=f"evaluation of the returned trajectory failed (solver status {result.status!r}): "
                               + _error_message(exc))
    sims = None
    if result is not None and _choice(cfg, "replay") == "mujoco":
        rec["replay"], sims = _replay(spec, integrator, dt, result)
    # wall: the whole plug-in call (transcription, code loading, solve); solve: the iterations only,
    # as each plug-in times its own solve call — the number to compare solvers by
    rec["wall_time_s"] = wall
    rec["solve_time_s"] = float(result.timings.get("solve", wall)) if result is not None else wall
    rec["time_per_iter_s"] = rec["solve_time_s"] / max(int(rec["iterations"]), 1)
    out = _finish(rec, result, cache_dir, run_dir)
    if result is not None and _choice(cfg, "viz") == "rerun":
        _visualize(spec, dt, out, result.xs, result.us, run_dir, sims)
    return out


def _replay(spec, integrator, dt: float, result) -> tuple[dict, dict | None]:
    """MuJoCo replay metrics (with the solver's feedback and feedforward-only) for the record."""
    try:
        from runners.physics.replay import replay_record

        return replay_record(spec, integrator, dt, result)
    except Exception as exc:  # noqa: BLE001 — a failed physical check never fails the run
        print(f"[warning] MuJoCo replay failed: {exc}", file=sys.stderr)
        return {"engine": "mujoco", "error": _error_message(exc)}, None


def _visualize(spec, dt: float, rec: dict, xs, us, run_dir: Path, sims: dict | None = None) -> None:
    """``trajectory.rrd`` in the run directory (a failure is a warning)."""
    try:
        from runners.physics.rerun_log import write_rrd

        path = write_rrd(run_dir / "trajectory.rrd", spec, xs, us, dt, trace=rec.get("trace"),
                         title=rec.get("run_name", spec.name), replay=sims)
        print(f"rerun recording: {path} (open with: python -m runners.physics.view {run_dir})")
    except Exception as exc:  # noqa: BLE001
        print(f"[warning] writing the Rerun recording failed: {exc}", file=sys.stderr)


def _finish(rec: dict, result, cache_dir: Path, run_dir: Path) -> dict:
    """Write the trajectory (if any) and the record into the cache and the run directory."""
    rec["provenance"] = records.provenance()
    cached_json, cached_npz = cache_dir / f"{rec['key']}.json", cache_dir / f"{rec['key']}.npz"
    run_dir.mkdir(parents=True, exist_ok=True)
    if result is not None:
        records.write_trajectory(cached_npz, result.xs, result.us)
        # from the result, not copied from the shared cache, which a concurrent sweep may rewrite meanwhile
        records.write_trajectory(run_dir / "trajectory.npz", result.xs, result.us)
    else:
        cached_npz.unlink(missing_ok=True)  # no stale trajectory beside an error record (another writer may race)
    plain, text = records.record_json(rec, source=str(cached_json))
    records.write_record(cached_json, text)
    records.write_record(run_dir / "record.json", text)
    if rec["status"] == "error":
        print(f"[error] {rec['run_name']}: {rec['message'].splitlines()[0]}", file=sys.stderr)
    print(_summary(rec))
    return plain


def _in_multirun() -> bool:
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def run_job(cfg: DictConfig) -> None:
    """One job: exit 2 for a refused configuration (nothing built, nothing solved; the run
    directory holds ``rejected.json`` saying why), exit 1 when the run's record has status
    ``error`` (the solver or the build raised; the record says why). Inside a sweep neither
    stops the other runs: a rejected job is listed and the sweep exits 2 at the end
    (runners/progress.py); an error record is a finished run."""
    # the next jobs of this (worker) process compose once per group choice (runners/sweep_composition.py)
    # and restore Hydra's singletons without rescanning its plugins (runners/hydra_state.py)
    sweep_composition.install()
    hydra_state.install()
    rejected = Path(HydraConfig.get().runtime.output_dir) / REJECTED_FILE
    rejected.unlink(missing_ok=True)  # a reused run directory: the verdict is this run's
    try:
        rec = run(cfg)
    except ConfigError as e:
        print(f"config error: {e}", file=sys.stderr, flush=True)
        records.write_json_atomic(rejected, {"error": str(e), "overrides": list(HydraConfig.get().overrides.task)})
        if not _in_multirun():
            raise SystemExit(2) from None
        return
    if rec.get("status") == "error" and not _in_multirun():
        raise SystemExit(1)


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_job(cfg)


if __name__ == "__main__":
    # the composed config's _target_s are checked before Hydra instantiates any; a sweep composes one
    # job per swept value up front, not every job (runners/sweep_validation.py)
    with targets.hydra_guard(), covering_validation():
        main()
