"""runners.reporting.report: reproduced beside published, marks, failures never blank, provenance."""
import pytest

from runners.reporting import report, tables
from tests.runners.test_tables import frame, make_record


@pytest.mark.parametrize("value, text, published, mark", [
    (1.0, "1.00", "1.0", "✓"),
    (0.96, "0.96", "1.0", "✓"),  # 1.0 at the published precision
    (0.8, "0.80", "1.0", "▼ −0.2"),
    (9.606, "9.606", "1.200", "▲ +8.41"),
    (1.2004, "1.200", "1.200", "✓"),
    (None, "fail (max_iter)", "1.197", "✗"),
    (1.5, "1.500", "N/A", "cannot compare"),
    (None, "fail (error)", "N/A", "cannot compare"),
    (None, tables.NOT_RUN, "0.3", "not run / 0.3"),
    (10.0, "10.0 (1.00)", "4.0e42 (1.3e43)", "▼ −4.0e42"),
])
def test_compare_marks(value, text, published, mark):
    out = report.compare(value, text, published)
    assert out.startswith(f"{text} / {published}") or out.startswith("not run")
    assert mark in out


def test_significant_digits():
    assert [report.significant_digits(s) for s in ("1.200", "0.8", "4.0e42", "10.9", "1.0")] == [4, 1, 2, 3, 2]


def test_report_puts_failures_and_provenance(tmp_path):
    recs = [make_record("iddp_euler", dt, s) for dt in tables.DTS for s in range(2)]
    recs += [make_record("croco_euler", 0.1, 0, status="error", success=False),
             make_record("croco_rk4", 0.1, 0, status="max_iter", success=False)]
    df = frame(tmp_path, recs)
    text = report.build_report(df, tmp_path / "rec", protocol=tmp_path / "missing.md")
    for needle in ("## Table I", "## Table II", "## Table III", "Published:", "cannot compare", "✓",
                   "fail (error)", "fail (max_iter)", "not run", "## Provenance", "Total compute time",
                   "Error messages", "RuntimeError: boom", "## Failed and error runs", "figures/figure1.png"):
        assert needle in text, needle
    # the report opens with the claims: C1-C4 under each protocol, then C5, C6, each claim on IDDP for both readings
    assert text.index("## Claims") < text.index("## Table I")
    claims_part = text[text.index("## Claims"):text.index("## Table I")]
    assert claims_part.count("| C1 |") == 3 * 2 and claims_part.count("| C2 |") == 3
    assert claims_part.count("| C6 |") == 2
    assert "| C1 | IDDP solves every instance" in claims_part and "**partly**" in claims_part  # only Euler ran
    # Table I: the paper's criterion first, the strict score second, both compared; Table III: power residual
    assert text.index("proportion of converged instances") < text.index("proportion of solved instances")
    assert text.count("Reproduced / published") == 5  # I, I strict, II, III power, III work–energy
    assert text.index("power residual Σ_k |ΔE_m,k/Δt − P_k|") < text.index("work–energy residual Σ_k |ΔE_m,k − W_k|")
    assert "median iterations (converged)" in text
    # a table cell is never blank
    for line in text.splitlines():
        if line.startswith("| ") and "---" not in line:
            assert "|  |" not in line and "| |" not in line, line


def test_penalty_baseline_scored_both_ways_and_at_its_real_iteration_count(tmp_path):
    """Croco converged on every seed in 40 iterations without meeting the waypoints: 1.00 by the paper's
    criterion (✓ against the published 1.0 at 10 ms), 0.00 by the strict one (▼), 40 iterations, not 500."""
    recs = [make_record("croco_euler", 0.01, s, success=False, cv=2e-2, iterations=40) for s in range(10)]
    df = frame(tmp_path, recs)
    text = report.build_report(df, tmp_path / "rec", protocol=tmp_path / "missing.md")
    grids = [line for line in text.splitlines() if line.startswith("| Croco | Euler | ")]
    assert any("1.00 / 1.0 ✓" in line for line in grids)
    assert any("0.00 / 1.0 ▼ −1.00" in line for line in grids)
    agg = text[text.index("## Aggregates"):text.index("## Failed")]
    row = next(line for line in agg.splitlines() if line.startswith("| Croco"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:7] == ["10", "10", "40", "0", "0", "0"]  # runs, converged, median it., not conv., solved, errors
    assert cells[7] == "40.0"  # sgm iterations at the real count
