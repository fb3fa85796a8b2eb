"""`make bench`: time per iteration and time to solution of every solver on the same
instances, in one process, interleaved, after a warm-up; ratios against Crocoddyl's FDDP
measured in the same run; IDDP's per-phase breakdown; scaling with N; performance profiles.

    python -m runners.bench            # configs/experiment/bench.yaml -> paper/BENCH.md, paper/figures/bench_*.png
    python -m runners.bench --quick    # a first look
    python -m runners.bench --report-only   # BENCH.md again from results/bench/bench.json (the raw measurements)

Only the solve is timed (the harness times each plug-in's ``run()``, ``timings["solve"]``: problem building,
code loading and the initial guess are excluded for every solver alike).
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from runners.targets import instantiate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "experiment" / "bench.yaml"
PHASES = ("derivatives", "backward_pass", "linear_rollout", "line_search")


def group_config(kind: str, name: str):
    """``configs/<kind>/<name>.yaml`` with the configs of its ``defaults`` list merged under it (as Hydra
    composes a group option that extends another, e.g. ``iddp_feasible`` on ``iddp``)."""
    cfg = OmegaConf.load(ROOT / "configs" / kind / f"{name}.yaml")
    parents = [d for d in cfg.get("defaults", []) if isinstance(d, str) and d != "_self_"]
    base = [group_config(kind, p) for p in parents]
    cfg = OmegaConf.merge(*base, cfg) if base else cfg
    return OmegaConf.masked_copy(cfg, [k for k in cfg if k != "defaults"])


#: the scaling entries whose per-iteration ratio to Crocoddyl-FDDP-Euler the headline gives, and their names there
HEADLINE_NAMES = {"iddp_euler": "IDDP-Euler", "iddp_paper_euler": "IDDP(§II)-Euler", "iddp_variational": "IDDP-variational"}


def plugin(kind: str, name: str, overrides: dict | None = None):
    """A solver / integrator instance from its config file, with overrides."""
    return instantiate(OmegaConf.merge(group_config(kind, name), overrides or {}), kind)


def problem(name: str, seed: int = 0, **overrides):
    cfg = OmegaConf.merge(OmegaConf.load(ROOT / "configs" / "problem" / f"{name}.yaml"), overrides)
    return instantiate(cfg, "problem", seed=seed)


class PhaseClock:
    """Accumulated wall time per phase of an IDDP iteration (``iddp.solve(clock=...)``), for the breakdown
    table. Plain tic/toc: a context manager per phase costs more than some phases at small N."""

    tic = staticmethod(time.perf_counter)

    def __init__(self):
        self.totals: dict[str, float] = {}

    def toc(self, phase: str, t0: float) -> None:
        self.totals[phase] = self.totals.get(phase, 0.0) + time.perf_counter() - t0


def measure(solver, spec, integrator, dt: float) -> dict:
    """One solve: status, iterations, solve time (the harness's), time per iteration; for IDDP also a second,
    clocked solve for the phase breakdown. The clock runs IDDP's Python loop (the compiled loop,
    `solver.loop: compiled`, has no stopwatch inside): its phases and its own time per iteration
    (``python_per_iter_s``) describe that loop, the timed solve is the default one."""
    from runners.metrics import evaluate

    clocked = hasattr(solver, "phase_clock")
    if clocked:
        solver.phase_clock = None
    res = solver.solve_problem(spec, integrator, dt)
    solve_s = float(res.timings.get("solve", math.nan))
    it = max(int(res.iterations), 1)
    try:
        success = bool(evaluate(spec, integrator, dt, res)["success"])
    except Exception:  # noqa: BLE001 — an unevaluable result is simply not a success
        success = False
    out = {"status": res.status, "success": success, "iterations": int(res.iterations), "solve_s": solve_s,
           "per_iter_s": solve_s / it, "phases": {}}
    if clocked:
        solver.phase_clock = clock = PhaseClock()
        again = solver.solve_problem(spec, integrator, dt)
        solver.phase_clock = None
        n = max(int(again.iterations), 1)
        out["phases"] = {k: v / n for k, v in clock.totals.items() if k in PHASES}
        out["python_per_iter_s"] = float(again.timings.get("solve", math.nan)) / n
    return out


def run_grid(cfg: dict, entries: dict, log) -> list[dict]:
    """Interleave every entry on every instance; the first pass over the first instance is a warm-up."""
    rows = []
    slow = set(cfg.get("slow_entries", []))
    labels = list(entries)
    first = True
    for dt in cfg["dts"]:
        for seed in cfg["seeds"]:
            spec = problem(cfg["problem"], seed=seed)
            for rep in range(cfg["repeats"] + (1 if first else 0)):
                warm = first and rep == 0
                order = labels[rep % len(labels):] + labels[:rep % len(labels)]  # rotate: no fixed position bias
                for label in order:
                    if label in slow and (seed > 4 or rep > (1 if first else 0)):
                        continue
                    solver, integrator = entries[label]
                    m = measure(solver, spec, integrator, dt)
                    if not warm:
                        rows.append({"label": label, "dt": dt, "N": round(spec.T / dt), "seed": seed, "rep": rep, **m})
                log(f"dt={dt} seed={seed} rep={rep}{' (warm-up)' if warm else ''} done")
            first = False
    return rows


def median(xs) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return statistics.median(xs) if xs else math.nan


def per_instance(rows: list[dict]) -> dict:
    """(label, dt, seed) -> median over repetitions of each timing."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["label"], r["dt"], r["seed"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        out[key] = {"per_iter_s": median([r["per_iter_s"] for r in rs]), "solve_s": median([r["solve_s"] for r in rs]),
                    "iterations": rs[0]["iterations"], "success": rs[0]["success"], "status": rs[0]["status"],
                    "phases": {p: median([r["phases"].get(p, math.nan) for r in rs]) for p in PHASES},
                    "python_per_iter_s": median([r.get("python_per_iter_s", math.nan) for r in rs])}
    return out


def scaling(cfg: dict, entries: dict, Ns: list[int], log) -> dict:
    """label -> [(N, median time per iteration)] on UR5 seed 0 with T fixed."""
    spec = problem(cfg["problem"], seed=0)
    out = {}
    for label in cfg["scaling"]["entries"]:
        solver, integrator = entries[label]
        pts = []
        for N in Ns:
            dt = spec.T / N
            ms = [measure(solver, spec, integrator, dt) for _ in range(2)]
            pts.append((N, min(m["per_iter_s"] for m in ms)))
            log(f"scaling {label} N={N}: {pts[-1][1] * 1e3:.3f} ms/iter")
        out[label] = pts
    return out


def loglog_slope(pts, n_min: int = 0) -> float:
    """Least-squares slope of log(time per iteration) vs log N, over N ≥ n_min."""
    pts = [p for p in pts if p[0] >= n_min]
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def linear_fit(pts) -> tuple[float, float]:
    """time per iteration ≈ a + b·N: (a fixed per-iteration cost [s], b per-stage cost [s]).

    Fitted on relative residuals (weights 1/t): an unweighted fit is decided by the largest N,
    where cache effects make the growth slightly superlinear, and then says nothing of ``a``."""
    t = np.array([p[1] for p in pts])
    b, a = np.polyfit([p[0] for p in pts], t, 1, w=1.0 / t)
    return float(a), float(b)


def performance_profile(inst: dict, labels: list[str]) -> dict:
    """Dolan–Moré: for each label, the sorted ratios solve_s / best solve_s over instances it solved."""
    instances = sorted({(dt, seed) for (_, dt, seed) in inst})
    ratios = {lab: [] for lab in labels}
    counted = 0
    for dt, seed in instances:
        times = {lab: inst[(lab, dt, seed)]["solve_s"] for lab in labels
                 if (lab, dt, seed) in inst and inst[(lab, dt, seed)]["success"]}
        present = [lab for lab in labels if (lab, dt, seed) in inst]
        if len(present) < len(labels):
            continue  # compare on instances every solver was run on
        counted += 1
        if not times:
            continue
        best = min(times.values())
        for lab, t in times.items():
            ratios[lab].append(t / best)
    return {"n_instances": counted, "ratios": {k: sorted(v) for k, v in ratios.items()}}


def _machine() -> str:
    import os

    from runners.records import _cpu_model

    return f"{_cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def _versions() -> str:
    from runners.records import PACKAGES, _version

    return ", ".join(f"{p} {_version(p) or '?'}" for p in PACKAGES)


def plots(scal: dict, prof: dict, labels: list[str], out_dir: Path, T: float) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for label, pts in scal.items():
        N = [p[0] for p in pts]
        t = [p[1] * 1e3 for p in pts]
        ax.loglog(N, t, "o-", label=f"{label} (slope {loglog_slope(pts):.2f})")
    ax.set_xlabel(f"N (stages), T = {T:g} s")
    ax.set_ylabel("time per iteration [ms]")
    ax.set_title("UR5 waypoints: time per iteration vs N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "bench_scaling.png", dpi=130)
    plt.close(fig)
    files.append("bench_scaling.png")
    fig, ax = plt.subplots(figsize=(5.5, 4))
    n = max(prof["n_instances"], 1)
    taus = np.logspace(0, 3, 200)
    for label in labels:
        r = np.asarray(prof["ratios"][label])
        ax.step(taus, [(r <= tau).sum() / n for tau in taus], where="post", label=label)
    ax.set_xscale("log")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("τ (time to solution / best)")
    ax.set_ylabel("fraction of instances solved within τ × best")
    ax.set_title(f"Performance profile, UR5 grid ({prof['n_instances']} instances; success = hard constraints met)",
                 fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "bench_profile.png", dpi=130)
    plt.close(fig)
    files.append("bench_profile.png")
    return files


def report(cfg, inst, scal, prof, solo, labels, ref, elapsed, files, measured: str | None = None,
           fig_dir: str = "paper/figures", steps: dict | None = None) -> str:
    """``steps``: ``{dt: N}`` of the measured task (N = T/dt)."""
    dts = cfg["dts"]
    steps = {d: "—" for d in dts} | dict(steps or {})  # no measurement at a dt: no N to print
    T = next((d * n for d, n in steps.items() if n != "—"), math.nan)
    lines = ["# Benchmark", "",
             f"Generated by `make bench` (`runners/bench.py`, `configs/experiment/bench.yaml`) on "
             f"{measured or datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}, {elapsed / 60:.1f} min.", "",
             f"* Machine: {_machine()}; one thread per solver (OPENBLAS_NUM_THREADS=1, Crocoddyl nthreads=1, "
             "IDDP threads=1) except in the Solo rows that name their thread count.",
             f"* Versions: {_versions()}.",
             f"* Problem: {cfg['problem']}, seeds {cfg['seeds'][0]}–{cfg['seeds'][-1]}, T = {T:g} s; "
             f"median over {cfg['repeats']} interleaved repetitions per instance, then over instances. "
             "Only the solve is timed (no problem building, no code generation).", ""]

    def ms(x):
        return "—" if not math.isfinite(x) else f"{x * 1e3:.3f}"

    lines += ["## Time per iteration [ms] (median over instances)", "",
              "| solver | " + " | ".join(f"dt = {int(d * 1000)} ms (N = {steps[d]})" for d in dts) + " |",
              "|---|" + "---|" * len(dts)]
    for lab in labels:
        cells = [ms(median([v["per_iter_s"] for (la, d, _), v in inst.items() if la == lab and d == dt]))
                 for dt in dts]
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    lines += ["", f"## Ratio to {ref} per iteration (same run)", "",
              "| solver | " + " | ".join(f"N = {steps[d]}" for d in dts) + " |", "|---|" + "---|" * len(dts)]
    ratio_at = {}
    for lab in labels:
        cells = []
        for dt in dts:
            a = median([v["per_iter_s"] for (la, d, _), v in inst.items() if la == lab and d == dt])
            b = median([v["per_iter_s"] for (la, d, _), v in inst.items() if la == ref and d == dt])
            r = a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan
            ratio_at[(lab, steps[dt])] = r
            cells.append("—" if not math.isfinite(r) else f"{r:.2f}")
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    lines += ["", "## Time to solution, iterations, success (median over instances; all time steps)", "",
              "| solver | time to solution [s] | iterations | success | solver converged |", "|---|---|---|---|---|"]
    for lab in labels:
        vs = [v for (la, _, _), v in inst.items() if la == lab]
        lines.append(f"| {lab} | {median([v['solve_s'] for v in vs]):.4f} | {median([v['iterations'] for v in vs]):.0f} | "
                     f"{sum(v['success'] for v in vs)}/{len(vs)} | {sum(v['status'] == 'converged' for v in vs)}/{len(vs)} |")
    lines += ["", "## IDDP iteration breakdown [ms per iteration] (median over instances)", "",
              "Phases are clocked in IDDP's Python loop (`solver.loop: python`, a second solve of each instance); "
              "the compiled loop (`solver.loop: compiled`, the default where its options allow, "
              "`solvers/iddp_loop.py`) runs the same steps in one numba call, with no clock inside: its time per "
              "iteration is the last column, the one the tables above use.", "",
              "| entry | N | derivatives | backward pass | linear rollout | line search | other | total, Python loop "
              "| default loop |",
              "|---|---|---|---|---|---|---|---|---|"]
    for lab in labels:
        if not lab.startswith("iddp"):
            continue
        for dt in dts:
            vs = [v for (la, d, _), v in inst.items() if la == lab and d == dt]
            ph = {p: median([v["phases"].get(p, math.nan) for v in vs]) for p in PHASES}
            tot = median([v.get("python_per_iter_s", math.nan) for v in vs])
            other = tot - sum(x for x in ph.values() if math.isfinite(x))
            default = median([v["per_iter_s"] for v in vs])
            lines.append(f"| {lab} | {steps[dt]} | " + " | ".join(ms(ph[p]) for p in PHASES)
                         + f" | {ms(other)} | {ms(tot)} | {ms(default)} |")
    first = next(iter(scal.values()))
    lines += ["", f"## Scaling with N (UR5 seed 0, T = {T:g} s) [ms per iteration]", "", "| solver | " + " | ".join(
        f"N = {n}" for n, _ in first) + " | log-log slope, all N | slope, N ≥ 100 | fixed + per-stage cost (relative fit) |",
        "|---|" + "---|" * (len(first) + 3)]
    for lab, pts in scal.items():
        a, b = linear_fit(pts)
        lines.append(f"| {lab} | " + " | ".join(ms(t) for _, t in pts) + f" | {loglog_slope(pts):.3f} | "
                     f"{loglog_slope(pts, 100):.3f} | {a * 1e3:.3f} ms + {b * 1e6:.1f} µs · N |")
    lines += ["", "A fixed per-iteration cost (work of the iteration independent of N) bends the log-log line "
              "at small N; the slope over N ≥ 100 is the asymptotic growth. Linear growth means a slope of "
              "1.0 ± 0.1 over all N.", ""]
    for lab, pts in scal.items():
        slope = loglog_slope(pts)
        verdict = "linear" if abs(slope - 1.0) <= 0.1 else "NOT linear"
        lines.append(f"slope {lab}: {slope:.3f} (all N), {loglog_slope(pts, 100):.3f} (N >= 100): {verdict}")
    if solo:
        from problems import codegen, lanes as lanes_module

        large = f"{codegen.LARGE_FUNCTION:_}".replace("_", " ")
        lines += ["", "## Solo tasks (IDDP, constrained variational integrator)", "",
                  f"Compiled (the default: C at `{codegen.DEFAULT_FLAGS}`; a function above {large} instructions is "
                  f"built at `{codegen.LARGE_FLAGS}` first and at `{codegen.BACKGROUND_FLAGS}` by a background process, "
                  "whose library later runs load: same outputs, "
                  "`problems/codegen.py`; the compiled loop evaluates the stage derivatives "
                  f"{lanes_module.LANES} stages per vector operation with their lanes library, "
                  f"`{lanes_module.OPT_FLAGS}`, built by a background process for a function that size: same outputs, "
                  "`problems/lanes.py`) and in CasADi's virtual machine (`compile: false`). Build: the first "
                  "run's code generation and compilation (0 when this machine's cache had the libraries); "
                  f"background: the wait for the background builds that run started (`{codegen.BACKGROUND_FLAGS}`, "
                  "lanes), before the timed runs; lanes build: the build of the lanes library the timed runs use "
                  "(from its sidecar, whenever it was built). None is "
                  "part of the solve time. Threads: the compiled loop's stage derivatives on that many threads "
                  "(`solver.threads`; the same iterates); the time per iteration is the median of the timed runs "
                  "(their spread in the last column).", "",
                  "| task | dt | path | build [s] | background build [s] | lanes build [s] | status | iterations "
                  "| time per iteration [ms] | time to solution [s] | timed runs [ms per iteration] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in solo:
            path = solo_path(s)
            build = f"{s['build_s']:.1f}" if "build_s" in s else "—"
            background = f"{s['background_build_s']:.1f}" if "background_build_s" in s else "—"
            lanes_build = "—" if not s.get("lanes") else (f"{s['lanes_build_s']:.1f}" if math.isfinite(s["lanes_build_s"])
                                                          else "n/a")  # a sidecar older than its build_s entry
            lines.append(f"| {s['problem']} | {s['dt']} | {path} | {build} | {background} | {lanes_build} | "
                         f"{s['status']} | "
                         f"{s['iterations']} | {ms(s['per_iter_s'])} | {s['solve_s']:.3f} | "
                         + (", ".join(ms(t) for t in s["per_iter_runs_s"]) if "per_iter_runs_s" in s else "—") + " |")
    lines += ["", "## Performance profile", "",
              f"Fraction of the {prof['n_instances']} instances (every solver run on them) solved — success: "
              "converged *and* hard constraints met to the task tolerance — within τ × the best time "
              "to solution: `paper/figures/bench_profile.png`. Penalty solvers (Crocoddyl) never meet the "
              "waypoints to tolerance, so they solve none.", ""]
    for lab in labels:
        r = prof["ratios"][lab]
        n = max(prof["n_instances"], 1)
        lines.append(f"* {lab}: solved {len(r)}/{prof['n_instances']}, fastest on "
                     f"{sum(1 for x in r if x == 1.0)}, within 2× best on {sum(1 for x in r if x <= 2)} "
                     f"({sum(1 for x in r if x <= 2) / n:.0%})")
    lines += ["", "## Headline", ""]
    # one line per headline number, `key: value`, so a script can read them back
    for lab, name in HEADLINE_NAMES.items():
        for n in sorted(n for (la, n) in ratio_at if la == lab and isinstance(n, int)):
            lines.append(f"per-iteration ratio {name} / Crocoddyl-FDDP-Euler at N={n}: {ratio_at[(lab, n)]:.3f}")
            lines.append("")
    for s in solo or []:  # the default (compiled, one thread) under the plain key; the others named
        path = solo_path(s)
        suffix = "" if path == "compiled" else (" (CasADi VM)" if path == "VM" else f" ({path.split(', ')[1]})")
        lines.append(f"{s['problem']} ms per iteration{suffix}: {s['per_iter_s'] * 1e3:.3f}")
        lines.append("")
    lines += ["Figures: " + ", ".join(f"`{fig_dir}/{f}`" for f in files), ""]
    return "\n".join(lines)


def bench_entries(cfg: dict, method_dir: Path | None = None) -> dict[str, dict]:
    """``{label: {solver, integrator, options}}``: every method of the registry groups ``cfg["methods"]``
    (runners/methods.py; a new method YAML with a ``table_row`` is benchmarked with no other edit), with
    ``cfg["options"][label]`` as solver overrides; or ``cfg["entries"]`` when given explicitly."""
    from runners import methods

    if cfg.get("entries"):
        return dict(cfg["entries"])
    groups = methods.load_methods(method_dir or methods.METHOD_DIR)
    out = {}
    for group in cfg.get("methods", methods.GROUPS):
        for m in groups.get(group, ()):
            out[m.name] = {"solver": m.solver, "integrator": m.integrator, "options": (cfg.get("options") or {}).get(m.name)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "paper" / "BENCH.md")
    ap.add_argument("--figures", type=Path, default=ROOT / "paper" / "figures")
    ap.add_argument("--config", type=Path, default=CONFIG)
    ap.add_argument("--raw", type=Path, default=ROOT / "results" / "bench" / "bench.json",
                    help="where the raw measurements are written (and read by --report-only)")
    ap.add_argument("--report-only", action="store_true", help="regenerate the report from --raw, measure nothing")
    args = ap.parse_args(argv)
    if args.report_only:
        raw = json.loads(args.raw.read_text())
        scal = {k: [tuple(p) for p in v] for k, v in raw["scaling"].items()}
        when = datetime.fromisoformat(raw["date"]).strftime("%Y-%m-%d %H:%M UTC")
        return write_report(raw["cfg"], raw["rows"], scal, raw["solo"], raw["elapsed_s"], args, when)
    cfg = OmegaConf.to_container(OmegaConf.load(args.config), resolve=True)["bench"]
    Ns = cfg["scaling"]["N"]
    if args.quick:
        q = cfg["quick"]
        cfg.update(seeds=q["seeds"], dts=q["dts"], repeats=q["repeats"])
        Ns = q["scaling_N"]
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[bench {time.perf_counter() - t0:7.1f}s] {msg}", flush=True)

    cfg["entries"] = bench_entries(cfg)
    entries = {lab: (plugin("solver", e["solver"], e.get("options")), plugin("integrator", e["integrator"]))
               for lab, e in cfg["entries"].items()}
    labels, ref = list(entries), cfg["reference"]
    if ref not in entries:
        raise SystemExit(f"bench.reference={ref!r} is not one of bench.entries: {labels}")
    rows = run_grid(cfg, entries, log)
    scal = scaling(cfg, entries, Ns, log)
    solo = []
    for s in cfg.get("solo", []):
        solo += solo_rows(s, log)
    elapsed = time.perf_counter() - t0
    args.raw.parent.mkdir(parents=True, exist_ok=True)
    args.raw.write_text(json.dumps({"cfg": cfg, "rows": rows, "scaling": scal, "solo": solo, "elapsed_s": elapsed,
                                    "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}, indent=1))
    log(f"raw measurements -> {args.raw}")
    return write_report(cfg, rows, scal, solo, elapsed, args)


def solo_rows(s: dict, log) -> list[dict]:
    """IDDP on one Solo task, compiled (the default) on each of ``s["threads"]`` thread counts (`solver.threads`;
    default ``[1]``) and in CasADi's virtual machine: each path's first run (its build, `problems.codegen.COMPILE_LOG`,
    0 when the libraries were cached), then ``s["repeats"]`` timed runs (default 1; the thread counts interleaved,
    so the machine's drift does not favour one), reported by their median time per iteration."""
    from problems import codegen
    from problems.ocp import forget_one_stage_functions

    spec, integrator = problem(s["problem"]), plugin("integrator", s["integrator"])
    threads, repeats = list(s.get("threads", [1])), int(s.get("repeats", 1))
    if not threads or any(not isinstance(n, int) or n < 1 for n in threads) or repeats < 1:
        raise SystemExit(f"bench.solo: threads must be a list of positive integers and repeats >= 1, got {s}")
    from problems import ocp as ocp_module

    out = []
    for compiled, counts in ((True, threads), (False, [1])):
        solvers = {n: plugin("solver", "iddp", {"compile": compiled, "threads": n}) for n in counts}
        forget_one_stage_functions()  # so that the lanes libraries found below are this task's
        built = sum(codegen.COMPILE_LOG.values())
        measure(solvers[counts[0]], spec, integrator, s["dt"])  # builds (or loads) the libraries: untimed
        build_s = sum(codegen.COMPILE_LOG.values()) - built
        background_s = 0.0
        if codegen.BACKGROUND_BUILDS:  # a large function's BACKGROUND_FLAGS library (same outputs): wait, then load it
            t0 = time.perf_counter()
            codegen.wait_background_builds()
            background_s = time.perf_counter() - t0
            forget_one_stage_functions()  # this process's derivative functions: derive and load them again
            measure(solvers[counts[0]], spec, integrator, s["dt"])
        # the lanes library the compiled runs evaluate the stage derivatives with (problems/lanes.py), and its build
        lanes_libs = [lib for lib, _, _ in ocp_module._LANES.values() if lib is not None]
        lanes_s = sum(codegen.build_seconds(lib) or math.nan for lib in lanes_libs) if lanes_libs else math.nan
        for n in counts[1:]:
            measure(solvers[n], spec, integrator, s["dt"])  # a warm-up of each further count
        runs = {n: [] for n in counts}
        for _ in range(repeats):
            for n in counts:
                runs[n].append(measure(solvers[n], spec, integrator, s["dt"]))
        for n in counts:
            m = sorted(runs[n], key=lambda r: r["per_iter_s"])[(repeats - 1) // 2]  # the median (lower, when even)
            row = {k: v for k, v in s.items() if k not in ("threads", "repeats")}
            out.append({**row, **m, "compiled": compiled, "threads": n, "repeats": repeats, "build_s": build_s,
                        "background_build_s": background_s, "lanes": bool(lanes_libs), "lanes_build_s": lanes_s,
                        "per_iter_runs_s": [r["per_iter_s"] for r in runs[n]]})
            log(f"solo {s['problem']} ({solo_path(out[-1])}): {m['status']} in {m['iterations']} iterations, "
                f"{m['per_iter_s'] * 1e3:.1f} ms per iteration (median of {repeats}), build {build_s:.1f} s"
                + (f", lanes library (built in {lanes_s:.1f} s)" if lanes_libs else "")
                + (f", then {background_s:.1f} s waiting for the background builds" if background_s else ""))
    return out


def solo_path(row: dict) -> str:
    """How a Solo row ran: ``compiled`` (one thread), ``compiled, 2 threads`` or ``VM``."""
    if not row.get("compiled", False):
        return "VM"
    n = int(row.get("threads", 1))
    return "compiled" if n == 1 else f"compiled, {n} threads"


def write_report(cfg: dict, rows: list[dict], scal: dict, solo: list[dict], elapsed: float, args,
                 measured: str | None = None) -> int:
    """Tables, figures and paper/BENCH.md from the measurements."""
    labels, ref = list(cfg["entries"]), cfg["reference"]
    inst = per_instance(rows)
    prof = performance_profile(inst, labels)
    steps = {r["dt"]: r["N"] for r in rows}
    T = next(iter(steps)) * next(iter(steps.values())) if steps else 1.0
    files = plots(scal, prof, labels, args.figures, T)
    fig_dir = args.figures.resolve()
    shown = fig_dir.relative_to(ROOT) if fig_dir.is_relative_to(ROOT) else fig_dir
    text = report(cfg, inst, scal, prof, solo, labels, ref, elapsed, files, measured, str(shown), steps or None)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
