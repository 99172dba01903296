"""The comparison table (eq. 8, executed-optimal, closed loop) at small sizes, and its panel."""
import numpy as np

from puma_uncertainty.figures import peg_in_hole as fig
from puma_uncertainty.peg_in_hole import comparison
from puma_uncertainty.peg_in_hole import paper_setting as ps


def test_compare_rows_and_panel(tmp_path):
    sc = ps.scene("notch")
    rows = comparison.compare(sc, ps.PAPER_MODEL, n_trials=2000, n_predict=4000, n_closed=60, n_samples=4000,
                              executed_samples=500, n_inner=40, n_grid=36)
    assert [r.planner for r in rows] == ["eq8", "executed", "closed loop", "closed loop, sensor"]
    for r in rows:
        assert 0 < r.predicted <= 1 and 0 < r.measured <= 1 and r.measured_se > 0
        assert abs(r.agreement_z) < 4   # independent seeds: 4 rows, each within 99.99 %
        assert r.as_dict()["planner"] == r.planner
    np.testing.assert_array_equal(rows[2].directions, rows[1].directions)
    assert comparison.improvement_z(rows[1], rows[0]) > 3
    path = fig.comparison_figure({"notch": rows}, tmp_path / "peg_comparison.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
