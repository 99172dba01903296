"""The cached velocity-profile sweep (config/velocity_profile_sweep.json) the suite shows: computed for
the configured impact model, its rows those the sweep gives, and its figure."""
from __future__ import annotations

import json
from dataclasses import asdict, replace

import pytest

from puma_uncertainty.paths import share_dir
from puma_uncertainty.suite.vp_sweep import TABLE, configured_impact, load_table, table_data
from puma_uncertainty.velocity_profile.sweep import SCENARIOS, sweep


def test_the_cached_table_is_the_configured_models_sweep():
    rows = load_table()
    assert rows is not None, "config/velocity_profile_sweep.json stale: python -m puma_uncertainty.suite.vp_sweep"
    assert [(r.tau_max, r.f_max, r.sigma_w0) for r in rows] == SCENARIOS
    # two scenarios recomputed: the same numbers (the sweep is deterministic)
    for k in (0, len(SCENARIOS) - 1):
        (fresh,) = sweep(configured_impact(), [SCENARIOS[k]])
        assert asdict(fresh) == pytest.approx(asdict(rows[k]), abs=1e-12)
    # the acceptance of issue 15 on the table: no baseline beats the optimiser by more than 1e-4
    assert max(r.shortfall for r in rows) <= 1e-4
    assert all(r.optimised <= r.upper_bound + 1e-9 for r in rows)


def test_a_table_for_another_impact_model_is_not_shown(tmp_path):
    rows = load_table(share_dir() / "config" / TABLE)
    other = replace(configured_impact(), gain=configured_impact().gain + 1.0)
    path = tmp_path / TABLE
    path.write_text(json.dumps(table_data(rows[:1], other)))
    assert load_table(path) is None
    path.write_text(json.dumps(table_data(rows[:1], configured_impact())))
    assert load_table(path) == rows[:1]
    assert load_table(tmp_path / "missing.json") is None


def test_sweep_figure(tmp_path):
    from puma_uncertainty.figures.velocity_profile import figure_sweep

    path = figure_sweep(tmp_path / "sweep.png", load_table())
    assert path.stat().st_size > 10_000
