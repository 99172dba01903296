"""The estimator's coverage as a campaign adapter: do its intervals cover the injected sigmas?

A trial is one core-level run of the control-uncertainty protocol
(``protocols.control.simulate``: ``n_directions`` x ``n_runs`` lines at the first
``n_places`` places, sensor ``sigma_c`` [m] with ``quantization`` [m], control ``sigma_m``
[m^(1/2)]) fitted by ``method`` (``ml``: maximum likelihood with profile intervals, ``wls`` /
``ols``: weighted / plain least squares); its events say whether the ``level`` interval of each
sigma covers the injected value (sigma_c: the effective one, quantization included).  The
prediction of both events is ``level``.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Experiment, Outcome, Prepared, choice
from puma_uncertainty.estimation.fit import least_squares, maximum_likelihood
from puma_uncertainty.protocols.control import (DEFAULT_PLACES, NOISE_MODELS, ControlUncertaintyProtocol,
                                                effective_sigma_c, simulate)

METHODS = ("ml", "wls", "ols")
_PROTOCOL = ControlUncertaintyProtocol()
DEFAULTS: dict[str, Any] = {"sigma_c": 2.54e-4, "sigma_m": 1.4e-3, "quantization": 0.0, "noise_model": "sde",
                            "method": "ml", "level": 0.95, "rate": 25.0, "n_directions": _PROTOCOL.n_directions,
                            "n_runs": _PROTOCOL.n_runs, "n_places": len(DEFAULT_PLACES),
                            "speed": _PROTOCOL.speed, "length": _PROTOCOL.length}


def protocol(cell: dict[str, Any]) -> ControlUncertaintyProtocol:
    n_places = cell["n_places"]
    if not (isinstance(n_places, int) and 1 <= n_places <= len(DEFAULT_PLACES)):
        raise ValueError(f"n_places={n_places!r}: must be an integer in 1 .. {len(DEFAULT_PLACES)}")
    return ControlUncertaintyProtocol(n_directions=int(cell["n_directions"]), n_runs=int(cell["n_runs"]),
                                      places=DEFAULT_PLACES[:n_places], speed=float(cell["speed"]),
                                      length=float(cell["length"]))


def check(cell: dict[str, Any]) -> None:
    choice(cell, "method", METHODS)
    choice(cell, "noise_model", NOISE_MODELS)
    for name in ("sigma_c", "sigma_m", "quantization"):
        if not (np.isfinite(float(cell[name])) and float(cell[name]) >= 0):
            raise ValueError(f"{name}={cell[name]!r}: must be finite and >= 0")
    if not 0.0 < float(cell["level"]) < 1.0:
        raise ValueError(f"level={cell['level']!r}: must lie in (0, 1)")
    if not float(cell["rate"]) > 0:
        raise ValueError(f"rate={cell['rate']!r}: must be > 0 [Hz]")
    protocol(cell)


def prepare(cell: dict[str, Any]) -> Prepared:
    level = float(cell["level"])
    return Prepared({"sigma_c": level, "sigma_m": level})


def trials(cell: dict[str, Any], prepared: Prepared, seeds: Sequence[np.random.SeedSequence]) -> list[Outcome]:
    p = protocol(cell)
    lines = p.lines(with_ik=False)
    level, q = float(cell["level"]), float(cell["quantization"])
    truth_c = effective_sigma_c(float(cell["sigma_c"]), q)
    out = []
    for s in seeds:
        data = simulate(p, float(cell["sigma_c"]), float(cell["sigma_m"]), np.random.default_rng(s), quantization=q,
                        noise_model=cell["noise_model"], rate=float(cell["rate"]), lines=lines).crossings().data
        if cell["method"] == "ml":
            fit = maximum_likelihood(data, level=level)
        else:
            fit = least_squares(data, weighted=cell["method"] == "wls", level=level)
        c, m = fit.covers(truth_c, float(cell["sigma_m"]))
        out.append({"sigma_c": bool(c), "sigma_m": bool(m)})
    return out


EXPERIMENT = Experiment("estimator_coverage", "the estimator's intervals: coverage of the injected sigmas",
                        DEFAULTS, check, prepare, trials)
