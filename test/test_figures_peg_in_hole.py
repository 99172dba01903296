"""Figure 8 PNG: written, non-trivial, and Psi curves of both estimators per step."""
import numpy as np

from puma_uncertainty.figures import peg_in_hole as fig
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps


def test_fig8_png(tmp_path):
    sc = ps.scene("notch")
    plan = op.plan_path(sc, ps.PAPER_MODEL, sc.start, n_samples=10_000, n_grid=36)
    path = fig.figure(sc, ps.PAPER_MODEL, plan, tmp_path / "peg_in_hole_fig8.png", paper_n=200,
                      sampling_n=2000, n_grid=36)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    curves = fig.psi_curves(sc, ps.PAPER_MODEL, plan, n_grid=36, paper_n=200, sampling_n=2000)
    assert len(curves) == len(plan.directions)
    for c in curves:
        assert np.all(c["sampling"] >= 0) and np.all(c["paper"] >= 0) and c["sampling"].max() > 0
        low, high = fig.probability_limits(c)
        assert low == 0.0 and high <= 1.0
        assert high == 1.0 or max(c["sampling"].max(), c["paper"].max()) < high


def test_probability_limits_clip_to_a_probability():
    flat = {"sampling": np.zeros(3), "sampling_se": np.zeros(3), "paper": np.zeros(3)}
    assert fig.probability_limits(flat) == (0.0, 1.0)
    wide = {"sampling": np.array([0.05]), "sampling_se": np.array([0.005]), "paper": np.array([0.5])}
    assert fig.probability_limits(wide) == (0.0, 1.15 * 0.5)
    assert fig.probability_limits({**wide, "paper": np.array([0.99])}) == (0.0, 1.0)
