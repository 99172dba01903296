"""Campaign specs: the shipped ones load, bad ones are refused in one line before anything runs;
the adapters' trials depend on their own seeds only (no Dask here)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from puma_uncertainty import cli
from puma_uncertainty.campaigns.registry import EXPERIMENTS
from puma_uncertainty.campaigns.report import band
from puma_uncertainty.campaigns.spec import SpecError, load_spec, parse_spec, trial_seeds

SPECS = Path(__file__).resolve().parent.parent / "config" / "campaigns"
GOOD = {"experiment": "velocity_profile", "seed": 3, "trials": 20, "chunk": 7,
        "settings": {"sigma_m": 1e-3, "tau_max": 5.0}, "grid": {"f_max": [8.0, 12.0], "planner": ["optimised", "constant"]}}


@pytest.mark.parametrize("path", sorted(SPECS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_spec_and_its_small_variant_load(path):
    full, small = load_spec(path), load_spec(path, small=True)
    assert full.experiment == small.experiment
    assert len(small.cells) <= len(full.cells) and small.total_trials < full.total_trials
    assert full.description


def test_the_sweep_has_the_issues_sizes():
    spec = load_spec(SPECS / "velocity_profile_sweep.yaml")
    settings = {(c["tau_max"], c["f_max"], c["sigma_w0"]) for c in spec.cells}
    assert len(settings) >= 12 and spec.trials >= 1000
    assert {c["planner"] for c in spec.cells} == {"optimised", "step_by_step", "constant"}


def test_cells_are_the_grid_product_with_defaults_filled_in():
    spec = parse_spec(GOOD)
    assert [(c["f_max"], c["planner"]) for c in spec.cells] == [(8.0, "optimised"), (8.0, "constant"),
                                                                (12.0, "optimised"), (12.0, "constant")]
    defaults = EXPERIMENTS["velocity_profile"].defaults
    assert all(c["tau_max"] == 5.0 and c["a_max"] == defaults["a_max"] for c in spec.cells)
    assert spec.chunks() == [(0, 7), (7, 14), (14, 20)]


def test_points_are_crossed_with_the_grid_in_order():
    spec = parse_spec({**GOOD, "settings": {"sigma_m": 1e-3},
                       "points": [{"tau_max": 5.0, "f_max": 8.0}, {"tau_max": 4.0, "sigma_w0": 0.02}],
                       "grid": {"planner": ["optimised", "constant"]}})
    defaults = EXPERIMENTS["velocity_profile"].defaults
    assert [(c["tau_max"], c["f_max"], c["sigma_w0"], c["planner"]) for c in spec.cells] == [
        (5.0, 8.0, defaults["sigma_w0"], "optimised"), (5.0, 8.0, defaults["sigma_w0"], "constant"),
        (4.0, defaults["f_max"], 0.02, "optimised"), (4.0, defaults["f_max"], 0.02, "constant")]
    assert spec.axes == ["tau_max", "f_max", "sigma_w0", "planner"]
    assert spec.as_dict()["points"] == [{"tau_max": 5.0, "f_max": 8.0}, {"tau_max": 4.0, "sigma_w0": 0.02}]
    alone = parse_spec({**GOOD, "settings": {}, "points": [{"tau_max": 5.0}], "grid": {}})
    assert len(alone.cells) == 1 and alone.axes == ["tau_max"]


@pytest.mark.parametrize("change, words", [
    ({"points": [{"tau_max": 5.0}]}, ["'tau_max'", "both settings and points"]),
    ({"points": [{"f_max": 5.0}]}, ["'f_max'", "both grid and points"]),
    ({"points": [{"warp": 1}]}, ["'warp'", "unknown"]),
    ({"points": []}, ["points", "non-empty list"]),
    ({"points": [{}]}, ["points", "non-empty mappings"]),
    ({"points": {"tau_max": 5.0}}, ["points"]),
    ({"points": [{"sigma_w0": -1.0}], "settings": {}}, ["sigma_w0", "-1.0"]),
])
def test_bad_points_are_refused_with_the_reason(change, words):
    _refused_in_one_line(change, words)


@pytest.mark.parametrize("change, words", [
    ({"experiment": "juggling"}, ["experiment='juggling'", "unknown"]),
    ({"settings": {"warp_speed": 3}}, ["'warp_speed'", "unknown"]),
    ({"grid": {"f_max": [1.0], "colour": ["red"]}}, ["'colour'"]),
    ({"grid": {}}, ["grid", "empty"]),
    ({"grid": {"sigma_w0": []}}, ["'sigma_w0'", "non-empty"]),
    ({"trials": 0}, ["trials=0"]),
    ({"trials": -5}, ["trials=-5"]),
    ({"trials": 2.5}, ["trials=2.5"]),
    ({"seed": -1}, ["seed=-1"]),
    ({"chunk": 0}, ["chunk=0"]),
    ({"grid": {"f_max": [8.0, -1.0]}}, ["f_max", "-1.0"]),
    ({"grid": {"planner": ["optimised", "oracle"]}}, ["planner='oracle'"]),
    ({"grid": {"tau_max": [1.0]}}, ["both"]),
    ({"trails": 5}, ["'trails'"]),
])
def test_bad_specs_are_refused_with_the_reason(change, words):
    _refused_in_one_line(change, words)


def _refused_in_one_line(change, words):
    """GOOD with ``change`` is refused in one line naming each of ``words``."""
    with pytest.raises(SpecError) as error:
        parse_spec({**GOOD, **change})
    message = str(error.value)
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)


def test_a_pybullet_peg_cell_is_predicted_on_the_tools_configuration_space():
    """The fixture the tool meets has the notch's rim rounded by the tool radius (0.2 plan units at
    0.05 m per unit): the straight plan's prediction there is the model's on that C-space (the same
    samples), far above the sharp notch's (0.41: more than 10 standard errors of 2 10^4 samples);
    the pocket's lip (0.4 units) is as thin as the tool at that scale and refused before anything runs."""
    from puma_uncertainty.peg_in_hole import optimiser as op
    from puma_uncertainty.peg_in_hole import paper_setting as ps
    from puma_uncertainty.protocols.peg_in_hole import PlaneMap

    peg = {"experiment": "peg_in_hole", "seed": 1, "trials": 4,
           "settings": {"plan": "straight", "n_predict": 20_000}, "grid": {"simulator": ["core", "pybullet"]}}
    core, pybullet = (EXPERIMENTS["peg_in_hole"].prepare(c) for c in parse_spec(peg).cells)
    scene = ps.scene("notch")
    world = PlaneMap(scale=0.05).configuration_space(scene)
    expected = op.predict_plan_success(world, ps.PAPER_MODEL, pybullet.payload, n=20_000, seed=12345,
                                       start=scene.start)
    assert pybullet.predicted["success"] == expected.rate
    assert pybullet.predicted["success"] - core.predicted["success"] > 10 * pybullet.info["predicted_se"]
    with pytest.raises(SpecError, match="thinner than the tool"):
        parse_spec({**peg, "settings": {"geometry": "pocket", "simulator": "pybullet"}, "grid": {"sigma_0": [0.1]}})
    parse_spec({**peg, "settings": {"geometry": "pocket", "simulator": "pybullet", "plane_scale": 0.08},
                "grid": {"sigma_0": [0.1]}})


def _one_line(err: str, *words: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("puma-uncertainty: error:"), err
    for word in words:
        assert word in lines[0], (word, err)


@pytest.mark.parametrize("change, word", [({"experiment": "juggling"}, "juggling"), ({"grid": {}}, "empty"),
                                          ({"trials": 0}, "trials=0"), ({"settings": {"warp": 1}}, "warp")])
def test_the_command_refuses_bad_specs_in_one_line_with_exit_2_and_runs_nothing(tmp_path, capsys, change, word):
    spec = tmp_path / "bad.yaml"
    spec.write_text(yaml.safe_dump({**GOOD, **change}))
    out = tmp_path / "out"
    code = cli.main(["campaign", str(spec), "--out", str(out), "--no-progress"])
    _, err = capsys.readouterr()
    assert code == 2
    _one_line(err, word)
    assert not out.exists()


def test_the_command_refuses_a_missing_spec_and_an_unreachable_scheduler(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["campaign", str(tmp_path / "none.yaml"), "--out", str(out)]) == 2
    _one_line(capsys.readouterr()[1], "no such file")
    spec = tmp_path / "good.yaml"
    spec.write_text(yaml.safe_dump(GOOD))
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = cli.main(["campaign", str(spec), "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "2",
                     "--out", str(out), "--no-progress"])
    assert code == 2
    _one_line(capsys.readouterr()[1], "unreachable", str(port))
    assert not out.exists()
    assert cli.main(["campaign", str(spec), "--scheduler", "127.0.0.1:1", "--out", str(out)]) == 2
    _one_line(capsys.readouterr()[1], "tcp://HOST:PORT")


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_a_trial_depends_on_its_own_seed_only(name):
    """The same trial seeds give the same outcomes in one chunk or in several, in any order."""
    spec = load_spec(SPECS / {"velocity_profile": "velocity_profile_sweep.yaml", "peg_in_hole": "peg_in_hole_plans.yaml",
                              "estimator_coverage": "estimator_coverage.yaml"}[name], small=True)
    adapter, cell = spec.adapter, spec.cells[0]
    prepared = adapter.prepare(cell)
    n = 6 if name == "estimator_coverage" else 12
    whole = adapter.trials(cell, prepared, trial_seeds(spec.seed, 0, n))
    back = adapter.trials(cell, prepared, trial_seeds(spec.seed, n // 2, n))
    front = adapter.trials(cell, prepared, trial_seeds(spec.seed, 0, n // 2))
    assert whole == front + back
    assert set(whole[0]) == set(prepared.predicted)


def test_the_band_is_three_binomial_standard_errors():
    lo, hi = band(1000, 0.5)
    se = np.sqrt(0.25 / 1000)
    assert abs(lo - (0.5 - 3 * se)) < 0.002 and abs(hi - (0.5 + 3 * se)) < 0.002
    lo, hi = band(1000, np.array([0.0, 1.0]))
    assert list(lo) == [0.0, 1.0] and list(hi) == [0.0, 1.0]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["velocity_profile_pybullet", "peg_in_hole_pybullet"])
def test_pybullet_trials_depend_on_their_own_seeds_only(name):
    """The worker's simulator is reused across chunks: each reset with a trial's seed re-draws the
    world from that seed alone, so one chunk or two give the same outcomes, and so does a trial
    run right after itself (the same seed: the fresh reset restarts the streams)."""
    pytest.importorskip("pybullet")
    spec = load_spec(SPECS / f"{name}.yaml", small=True)
    adapter, cell = spec.adapter, spec.cells[0]
    assert adapter.sim_trials.applies(cell)
    prepared = adapter.prepare(cell)
    assert 0.1 < prepared.predicted["success"] < 0.95
    whole = adapter.trials(cell, prepared, trial_seeds(spec.seed, 0, 4))
    assert adapter.trials(cell, prepared, trial_seeds(spec.seed, 3, 4)) == whole[3:]
    back = adapter.trials(cell, prepared, trial_seeds(spec.seed, 2, 4))
    front = adapter.trials(cell, prepared, trial_seeds(spec.seed, 0, 2))
    assert whole == front + back


def test_the_command_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["campaign", "--help"])
    out = capsys.readouterr()[0]
    assert exit_.value.code == 0 and "usage: puma-uncertainty campaign" in out
    for option in ("--workers", "--scheduler", "--out", "--small"):
        assert option in out
