"""runners.reporting.reference: the committed runs regenerate the committed report, and freezing loses nothing
the report reads."""
import json
import shutil
import subprocess
import sys

from runners import records

from runners.reporting import claims, collect, reference, report, tables
from tests.runners.test_tables import make_record

REF = reference.REFERENCE


def _write(d, recs):
    for r in recs:
        records.write_record(d / f"{r['key']}.json", r)


def test_freeze_drops_traces_but_keeps_what_the_report_reads(tmp_path):
    """A frozen copy gives the same DataFrame (every column the tables use), the same report text, and keeps
    the C6 trace whole; other traces are dropped and marked with their length."""
    src = tmp_path / "records"
    trace = [{"iter": i, "primal_residual": 1.0, "dual_residual": 1.0, "mu": 10.0, "alpha": 1.0} for i in range(30)]
    recs = [make_record("iddp_euler", dt, s) for dt in tables.DTS for s in range(3)]
    for r in recs:
        r["trace"] = trace
    c6 = make_record("iddp+variational_constrained", 0.02, 0, problem="solo8_bowing", iterations=30)
    c6["trace"] = trace
    _write(src, recs + [c6])
    n = reference.freeze(src, tmp_path / "ref")
    assert n == len(recs) + 1
    frozen = tmp_path / "ref" / "records"
    kept = json.loads((frozen / f"{c6['key']}.json").read_text())
    assert len(kept["trace"]) == 30 and "trace_omitted" not in kept
    slim = json.loads((frozen / f"{recs[0]['key']}.json").read_text())
    assert slim["trace"] == [] and slim["trace_omitted"] == 30
    a, b = collect.load_records(src), collect.load_records(frozen)
    assert a.drop(columns=["path"], errors="ignore").equals(b.drop(columns=["path"], errors="ignore"))
    assert report.build_report(a, src, figure_notes=report.figure_notes(a)) == \
        report.build_report(b, frozen, figure_notes=report.figure_notes(b))
    assert claims.load_traces(b, frozen).keys() == {c6["key"]}


def _committed_tree(dst):
    """``paper/`` and ``results/reference/`` as committed (HEAD), so that a user's own `make tables` or
    `freeze` in the working tree does not make this test fail; the working tree outside a git checkout."""
    root = records.ROOT
    if (root / ".git").exists() and shutil.which("git"):
        archive = subprocess.run(["git", "archive", "HEAD", "paper", "results/reference"], cwd=root,
                                 capture_output=True, check=True).stdout
        dst.mkdir(parents=True, exist_ok=True)
        subprocess.run(["tar", "-x", "-C", str(dst)], input=archive, check=True)
    else:
        shutil.copytree(root / "paper", dst / "paper")
        shutil.copytree(REF, dst / "results" / "reference")
    return dst / "paper", dst / "results" / "reference"


def test_committed_report_is_what_the_committed_runs_give(tmp_path):
    """`python -m runners.reporting.reference report` on the committed runs rewrites the committed REPORT.md, tables
    and claims byte for byte: the report can be audited from a checkout."""
    committed, ref = _committed_tree(tmp_path / "committed")
    assert (ref / "records").is_dir() and any((ref / "records").glob("*.json")), \
        "results/reference/records is missing: run `python -m runners.reporting.reference freeze` and commit it"
    out = tmp_path / "paper"
    shutil.copytree(committed, out)
    n = reference.regenerate(ref, out / "tables", out / "REPORT.md", protocol=committed / "PROTOCOL.md")
    assert n > 0
    for rel in ("REPORT.md", "tables/claims.md", "tables/table1.md", "tables/table2.md", "tables/table3.md",
                "tables/robustness.md", "tables/robustness_heldout.md"):
        assert (out / rel).read_text() == (committed / rel).read_text(), \
            f"paper/{rel} is not what results/reference gives: run `python -m runners.reporting.reference report` and commit"


def test_cli_refuses_a_missing_reference(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "runners.reporting.reference", "report", "--reference", str(tmp_path)],
                          cwd=records.ROOT, capture_output=True, text=True)
    assert proc.returncode != 0 and "freeze" in proc.stderr
