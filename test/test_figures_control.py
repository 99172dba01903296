"""The control-uncertainty figures (Figs. 2-5) are written as PNGs from a core-level run."""
import numpy as np
import pytest

from puma_uncertainty.estimation.estimator import UncertaintyEstimator
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate
from puma_uncertainty.figures.control import control_figures, plot_confidence, plot_paths

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def fitted():
    protocol = ControlUncertaintyProtocol(n_runs=15, places=(("middle", (0.6, -0.15005, 0.5)),))
    ex = simulate(protocol, 2.54e-4, 1.4e-3, np.random.default_rng(2), quantization=1.778e-4,
                  lines=protocol.lines(with_ik=False))
    est = UncertaintyEstimator()
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(ex.pose_times, ex.pose_positions)
    estimate = est.fit()
    return est.runs().runs, est.crossing_data()[0], estimate


def test_all_four_figures_are_written(fitted, tmp_path):
    runs, data, estimate = fitted
    out = control_figures(runs, data, estimate, tmp_path / "figures")
    assert sorted(out) == ["fig2_paths", "fig3_histogram", "fig4_variances", "fig5_confidence"]
    for path in out.values():
        assert path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_bad_input_is_refused(fitted, tmp_path):
    _, _, estimate = fitted
    with pytest.raises(ValueError, match="no runs"):
        plot_paths([], tmp_path / "x.png")
    untested = type(estimate)(**{**estimate.__dict__, "distances": []})
    with pytest.raises(ValueError, match="no distance"):
        plot_confidence(untested, tmp_path / "y.png")


@pytest.mark.parametrize("n_directions", [8, 12])
def test_fig2_title_counts_the_directions_drawn(tmp_path, n_directions, monkeypatch):
    from puma_uncertainty.figures import control as figures

    protocol = ControlUncertaintyProtocol(n_directions=n_directions, n_runs=3,
                                          places=(("middle", (0.6, -0.15005, 0.5)),))
    ex = simulate(protocol, 2.54e-4, 1.4e-3, np.random.default_rng(4), lines=protocol.lines(with_ik=False))
    est = UncertaintyEstimator()
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(ex.pose_times, ex.pose_positions)
    runs = est.runs().runs
    assert len(figures.first_star(runs)) == n_directions
    titles = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: titles.append(fig.axes[0].get_title()) or path)
    figures.plot_paths(runs[:16], tmp_path / "a.png")  # 16 runs, but n_directions directions
    assert titles == [f"Motions in {n_directions} directions; circles every 1 in"]
