"""A campaign's rows as one family: Holm's step-down over exact binomial tests, each row's error
against 0.03, in the JSON, the table and the calibration figure (no Dask, no simulator)."""
from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.campaigns.experiment import Prepared
from puma_uncertainty.campaigns.family import ERROR_TOLERANCE, FAMILY_ALPHA, family_summary, holm_adjusted
from puma_uncertainty.campaigns.report import rows, table, to_json, write_outputs
from puma_uncertainty.campaigns.runner import CampaignResult, CellResult
from puma_uncertainty.campaigns.spec import parse_spec

SPEC = {"experiment": "velocity_profile", "seed": 3, "trials": 1000, "settings": {"sigma_m": 1e-3},
        "grid": {"f_max": [8.0, 12.0, 16.0, 20.0]}}


def closed_testing(p: np.ndarray) -> np.ndarray:
    """Holm's adjusted p-values from their definition: the closure of Bonferroni tests, the largest
    Bonferroni p-value, min(1, |S| min_S p), over every intersection S that holds the hypothesis."""
    m = p.size
    out = np.zeros(m)
    for size in range(1, m + 1):
        for subset in itertools.combinations(range(m), size):
            local = min(1.0, size * min(p[j] for j in subset))
            for i in subset:
                out[i] = max(out[i], local)
    return out


def test_holm_on_a_hand_worked_example():
    # sorted: 0.005 (x4 = 0.02), 0.01 (x3 = 0.03), 0.03 (x2 = 0.06), 0.04 (x1 = 0.04 -> 0.06, monotone)
    adjusted = holm_adjusted([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02])
    # step down at 0.05: 0.005 <= 0.05/4 and 0.01 <= 0.05/3 rejected, 0.03 > 0.05/2 stops it
    assert list(adjusted <= 0.05) == [True, False, False, True]
    np.testing.assert_allclose(holm_adjusted([0.2, 0.9]), [0.4, 0.9])   # 2 x 0.2, then 0.9
    assert holm_adjusted([0.3]).tolist() == [0.3] and holm_adjusted([0.6, 0.6]).tolist() == [1.0, 1.0]


def test_holm_is_the_closure_of_bonferroni_tests():
    rng = np.random.default_rng(23)
    for m in (1, 2, 5, 8):
        for _ in range(20):
            p = rng.uniform(0, 1, m) ** 3
            p[rng.integers(m)] = p[0]   # ties
            np.testing.assert_allclose(holm_adjusted(p), closed_testing(p), rtol=0, atol=1e-15)


def test_holm_leaves_nan_out_and_refuses_bad_p_values():
    adjusted = holm_adjusted([0.01, math.nan, 0.02])
    assert math.isnan(adjusted[1])
    np.testing.assert_allclose(adjusted[[0, 2]], [0.02, 0.02])
    assert holm_adjusted([]).size == 0
    with pytest.raises(ValueError, match="1.5"):
        holm_adjusted([0.1, 1.5])


def test_the_holm_family_holds_its_error_rate_where_single_tests_do_not():
    """Under the null (every count drawn from its prediction), a family of 8 cells rejects some row
    in at most 5 % of the families (within 3 binomial standard errors of 150 families); the same
    p-values unadjusted reject in 1 - 0.95^8 = 34 %."""
    rng = np.random.default_rng(7)
    predicted = np.linspace(0.3, 0.95, 8)
    n, families = 1000, 150
    holm = plain = 0
    for _ in range(families):
        k = rng.binomial(n, predicted)
        p = np.array([stats.binomtest(int(a), n, b).pvalue for a, b in zip(k, predicted)])
        holm += bool(np.any(holm_adjusted(p) <= FAMILY_ALPHA))
        plain += bool(np.any(p <= FAMILY_ALPHA))
    limit = FAMILY_ALPHA + 3 * math.sqrt(FAMILY_ALPHA * (1 - FAMILY_ALPHA) / families)
    assert holm / families <= limit, holm
    assert plain / families > 0.25, plain


def _result(successes: list[int], predicted: list[float], trials: int = 1000) -> CampaignResult:
    spec = parse_spec({**SPEC, "trials": trials})
    cells = []
    for cell, k, p in zip(spec.cells, successes, predicted):
        hits = np.zeros(trials, dtype=bool)
        hits[:k] = True
        cells.append(CellResult(cell, Prepared({"success": p}), {"success": hits}))
    return CampaignResult(spec, cells, workers=1, scheduler="", elapsed=1.0)


def test_the_rows_carry_the_exact_tests_their_holm_p_values_and_the_error_against_0_03():
    # cell 3 is off by 0.05 (z = -3.6): rejected alone, the others not
    result = _result([512, 690, 845, 850], [0.5, 0.7, 0.85, 0.9])
    data = rows(result)
    exact = [stats.binomtest(r["successes"], r["trials"], r["predicted"]).pvalue for r in data]
    np.testing.assert_allclose([r["binomial_p_value"] for r in data], exact, rtol=1e-12)
    np.testing.assert_allclose([r["holm_p_value"] for r in data], closed_testing(np.array(exact)), rtol=1e-12)
    assert [r["holm_rejected"] for r in data] == [False, False, False, True]
    assert [r["within_error"] for r in data] == [True, True, True, False]
    assert ERROR_TOLERANCE == 0.03 and data[3]["abs_error"] == pytest.approx(0.05)
    family = to_json(result)["family"]
    assert family == family_summary(data)
    assert family["passes"] is False and family["rejected"] == [3] and family["within_error"] == 3
    assert family["largest_abs_z"] == pytest.approx(0.05 / math.sqrt(0.9 * 0.1 / 1000))
    text = table(result)
    assert "| Holm p |" in text and "**0.0500**" in text
    assert "Family: Holm-corrected exact binomial test of the 4 rows at 0.05: **fails** (cell 3 success rejected)" in text
    assert "3/4 within 0.03" in text


def test_a_family_in_agreement_passes_and_is_written_out(tmp_path):
    result = _result([505, 712, 842, 896], [0.5, 0.7, 0.85, 0.9])
    paths = write_outputs(result, tmp_path)
    data = json.loads(paths["json"].read_text())
    assert data["family"]["passes"] is True and data["family"]["rejected"] == []
    assert data["family"]["smallest_holm_p_value"] == pytest.approx(min(r["holm_p_value"] for r in data["rows"]))
    assert "**passes**" not in paths["table"].read_text() and ": passes;" in paths["table"].read_text()
    png = paths["figure"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_the_calibration_figure_draws_three_standard_error_bars(tmp_path, monkeypatch):
    import matplotlib.axes

    from puma_uncertainty.campaigns.report import band
    from puma_uncertainty.figures.campaign import calibration_figure

    drawn = []
    original = matplotlib.axes.Axes.errorbar

    def spy(self, x, y, *args, **kwargs):
        drawn.append((np.asarray(x), np.asarray(y), np.asarray(kwargs["yerr"])))
        return original(self, x, y, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "errorbar", spy)
    data = rows(_result([505, 712, 842, 896], [0.5, 0.7, 0.85, 0.9]))
    calibration_figure(tmp_path / "c.png", data, band, "t", ERROR_TOLERANCE)
    (x, y, yerr), = drawn
    np.testing.assert_allclose(x, [r["predicted"] for r in data])
    np.testing.assert_allclose(y, [r["measured"] for r in data])
    np.testing.assert_allclose(yerr, [3 * math.sqrt(r["predicted"] * (1 - r["predicted"]) / 1000) for r in data])
