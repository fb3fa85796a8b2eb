"""runners.reporting.agreement: this machine's runs paired with the reference runs by configuration."""
from runners.reporting import agreement, report, tables
from tests.runners.test_tables import frame, make_record


def test_pairs_by_configuration_and_counts_each_kind_of_agreement(tmp_path):
    """Seeds 0-3 at 10 ms: seed 0 identical, seed 1 other iteration count, seed 2 cost off by 1e-6
    (beyond 1e-8), seed 3 other status; seed 4 has no reference run and is not paired."""
    ref = frame(tmp_path / "ref", [make_record("iddp_euler", 0.01, s, cost=2.0, iterations=40) for s in range(4)])
    mine = [make_record("iddp_euler", 0.01, 0, cost=2.0 + 1e-9, iterations=40, version="v2"),
            make_record("iddp_euler", 0.01, 1, cost=2.0, iterations=41, version="v2"),
            make_record("iddp_euler", 0.01, 2, cost=2.0 + 2e-6, iterations=40, version="v2"),
            make_record("iddp_euler", 0.01, 3, status="max_iter", success=False, cost=2.0, iterations=40,
                        version="v2"),
            make_record("iddp_euler", 0.01, 4, version="v2")]
    df = frame(tmp_path / "mine", mine)
    t = agreement.compare(df, ref)
    assert len(t) == 1
    row = t.iloc[0]
    assert (row.n, row.same_status, row.same_iterations, row.same_cost) == (4, 3, 3, 3)
    text = report.build_report(df, tmp_path / "mine" / "rec", reference=ref)
    assert "## This machine vs the reference runs" in text and "| IDDP / Euler | 10 ms | 4 | 3/4 | 3/4 | 3/4 |" in text
    # the reference against itself: everything agrees; without a reference there is no section
    t_self = agreement.compare(ref, ref).iloc[0]
    assert t_self.same_iterations == t_self.same_cost == t_self.n == 4
    assert "This machine vs" not in report.build_report(df, tmp_path / "mine" / "rec")
