"""The ROS-free protocol: predicted plan success agrees with trials, beats straight-to-goal."""
import json

from puma_uncertainty.protocols import peg_in_hole as ex
from puma_uncertainty.peg_in_hole import paper_setting as ps


def test_protocol_small(tmp_path):
    results = ex.run_all(n_trials=1000, n_predict=8000, n_samples=10_000, seed=3, out_dir=tmp_path)
    assert [r.name for r in results] == ["notch", "pocket"]
    for r in results:
        assert abs(r.agreement_z) <= 3.0
        assert r.improvement_z > 5.0
        assert r.plan.rest_on_goal
    data = json.loads((tmp_path / "peg_in_hole.json").read_text())
    assert data[0]["plan"]["waypoints"][0] == ps.NOTCH["start"]


def test_plane_map_of_the_sim_client():
    import math

    import numpy as np
    import pytest

    from puma_uncertainty.clients.peg_in_hole import PlaneMap

    pm = PlaneMap(origin=(0.6, 0.25), scale=0.05, tool_radius=0.005)
    q = np.array([[-1.2, 1.5], [0.0, -1.0]])
    np.testing.assert_allclose(pm.to_plan(pm.to_sim(q)), q)
    m = pm.sim_model(ps.PAPER_MODEL)
    assert m["sigma_0"] == pytest.approx(0.005) and m["v"] == pytest.approx(0.05)
    # variance per metre: (sqrt(s) sigma_m)^2 * (s L) = s^2 sigma_m^2 L, lengths scale by s
    assert m["sigma_m"] ** 2 * 0.05 == pytest.approx(0.05 ** 2 * 0.03)
    poly = np.array(pm.fixture_polygon(ps.scene("notch"))).reshape(-1, 2)
    assert len(poly) == 8 and math.isclose(poly[:, 1].max(), 0.05 * 0.0 - 0.005, abs_tol=1e-9)
    # the 2-D model's world is exact: whatever environment noise puma_sim had is switched off
    params = pm.sim_parameters(ps.scene("notch"), ps.PAPER_MODEL)
    assert params["sigma_w0"] == params["sigma_w"] == params["sigma_w_slope"] == 0.0
    with pytest.raises(ValueError):
        PlaneMap(scale=0.0)
