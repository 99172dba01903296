"""The estimator's DiagnosticStatus (``uncertainty/estimate``): its keys from an estimate and back.

The keys and their meaning are listed in :mod:`puma_uncertainty.nodes.uncertainty_estimator`;
the planner and the suite read and write the same message, so the conversion lives here.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray

if TYPE_CHECKING:   # the planner reads estimates: it need not import the fits (scipy.stats, optimize)
    from puma_uncertainty.estimation.estimator import Estimate

STATUS_NAME = "uncertainty_estimator: control uncertainty"


def _number(x: float | int | None) -> str:
    return "nan" if x is None else repr(float(x)) if isinstance(x, float) else str(x)


def estimate_key_values(estimate: Estimate) -> list[tuple[str, str]]:
    """The DiagnosticStatus keys of an estimate (nodes.uncertainty_estimator's docstring), in order."""
    kv: list[tuple[str, str]] = [("sigma_c", _number(estimate.sigma_c)), ("sigma_m", _number(estimate.sigma_m)),
                                 ("method", "ml"), ("interval_level", _number(estimate.level))]
    for prefix, fit in (("ml", estimate.ml), ("ls", estimate.ols), ("wls", estimate.wls)):
        kv += [(f"{prefix}.sigma_c", _number(fit.sigma_c)), (f"{prefix}.sigma_m", _number(fit.sigma_m)),
               (f"{prefix}.sigma_c.low", _number(fit.sigma_c_interval[0])),
               (f"{prefix}.sigma_c.high", _number(fit.sigma_c_interval[1])),
               (f"{prefix}.sigma_m.low", _number(fit.sigma_m_interval[0])),
               (f"{prefix}.sigma_m.high", _number(fit.sigma_m_interval[1])),
               (f"{prefix}.interval_method", fit.interval_method)]
    kv += [("n_runs", str(estimate.n_runs)), ("n_rejected_runs", str(estimate.n_rejected_runs)),
           ("n_crossings", str(estimate.n_crossings)), ("n_commands", str(estimate.n_commands)),
           ("n_poses", str(estimate.n_poses)), ("n_invalid", str(estimate.n_invalid)),
           ("confidence", _number(estimate.confidence)),
           ("model_accepted", {True: "true", False: "false", None: "untested"}[estimate.model_accepted]),
           ("n_distances_accepted", str(estimate.n_distances_accepted)),
           ("n_distances_tested", str(estimate.n_distances_tested))]
    for k, d in enumerate(estimate.distances, start=1):
        p = f"distance.{k}"
        kv += [(f"{p}.radius", _number(d.radius)), (f"{p}.count", str(d.count)), (f"{p}.mean", _number(d.mean)),
               (f"{p}.variance", _number(d.variance)), (f"{p}.predicted_variance", _number(d.predicted_variance)),
               (f"{p}.chi2", _number(d.chi2)), (f"{p}.dof", "nan" if d.dof is None else str(d.dof)),
               (f"{p}.p", _number(d.p_value)), (f"{p}.confidence", _number(d.confidence_level)),
               (f"{p}.verdict", d.verdict or "untested")]
    return kv


def parse_estimate(msg: DiagnosticArray) -> dict[str, str]:
    """The key/value pairs of the estimator's status in ``msg`` (empty dict if absent)."""
    for status in msg.status:
        if status.name == STATUS_NAME:
            return {kv.key: kv.value for kv in status.values}
    return {}
