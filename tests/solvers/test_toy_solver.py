"""Adding a solver is one module + one solver YAML + one method YAML: a toy plug-in written to a temporary
path appears in Table I, in the report's aggregates and in `make bench`'s entries with no other edit."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from conftest import write_method_yaml

from runners.reporting import tables

ROOT = Path(__file__).resolve().parents[2]

TOY = textwrap.dedent('''
    """A toy solver: returns the shared guess and says it converged."""
    from solvers.base import Solver
    from solvers.result import Result

    class Toy(Solver):
        name = "zz_toy"
        def prepare(self, problem, callback=None):
            self.guess = (problem.xs0, problem.us0)
        def run(self):
            pass
        def result(self):
            return Result("converged", *self.guess, iterations=1, trace=[{"primal_residual": 0.0}])
''')

PROBE = textwrap.dedent('''
    import json, sys
    from runners import bench
    from runners.reporting import collect, report, tables
    df = collect.load_records(sys.argv[1])
    t1 = tables.table1(df)
    agg = report.aggregate_section(df)
    entries = bench.bench_entries({"methods": ["paper", "peer"]})
    print(json.dumps({"table1": t1.rows, "aggregates": agg, "bench": list(entries)}))
''')


def test_a_toy_solver_appears_in_table1_aggregates_and_bench(tmp_path):
    pkg = tmp_path / "toy_plugins"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "toy_solver.py").write_text(TOY)
    solver_yaml = ROOT / "configs" / "solver" / "zz_toy.yaml"
    method_yaml = ROOT / "configs" / "method" / "zz_toy_euler.yaml"
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "IDDP_BENCH_EXTRA_TARGETS": "toy_plugins"}
    try:
        solver_yaml.write_text("_target_: toy_plugins.toy_solver.Toy\n")
        write_method_yaml(method_yaml.parent, "zz_toy_euler", "zz_toy", "euler", "Toy", "paper", 99)
        run = subprocess.run([sys.executable, "-m", "runners.solve", "method=zz_toy_euler", "dt=0.1", "seed=0",
                              f"protocol={tables.PROTOCOL}",  # the tables' protocol
                              f"records_dir={tmp_path / 'records'}", "verbose=false",
                              f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, env=env, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        probe = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path / "records")], cwd=ROOT, env=env,
                               capture_output=True, text=True)
        assert probe.returncode == 0, probe.stderr
        out = json.loads(probe.stdout.strip().splitlines()[-1])
    finally:
        solver_yaml.unlink(missing_ok=True)
        method_yaml.unlink(missing_ok=True)
    toy_rows = [r for r in out["table1"] if r[0] == "Toy"]
    assert toy_rows and toy_rows[0][1] == "euler"  # the integrator column of its table_row
    assert toy_rows[0][5].startswith("1.00")  # Δt = 100 ms: the one run, converged by its own account
    assert any("Toy" in line for line in out["aggregates"])
    assert "zz_toy_euler" in out["bench"]
