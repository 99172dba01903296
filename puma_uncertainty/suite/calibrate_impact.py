"""The impact model's calibration (config/planner.yaml).

Calibration (``python -m puma_uncertainty.suite.calibrate_impact [REPETITIONS [HELD_OUT_REPETITIONS]] [--ros]``): impacts
at ``CALIBRATION_SPEEDS`` on puma_sim in process (``transport.in_process.InProcessSim``: the same
trial outcomes as through the node, much faster; ``--ros``: through the node), Gaussian maximum
likelihood (``velocity_profile.impact.calibrate``, heteroscedastic), printed as the
``velocity_profile.impact_*`` defaults of ``ros/velocity_profile_server.py``; then impacts at the
``HELD_OUT_SPEEDS`` between them, and the model's scatter ratio (``impact.scatter_ratio``: rms of
the standardized residuals, 1 when the scatter is right) on both.
"""
from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from puma_uncertainty.clients.session import ros_session
from puma_uncertainty.clients.velocity_profile import VelocityProfileClient
from puma_uncertainty.protocols.velocity_profile import (GuardedApproach, TrialProtocol, TrialRecord, free_force,
                                                         measure_impacts, run_trial)
from puma_uncertainty.campaigns.simulators import base_parameters, trial_simulator
from puma_uncertainty.sim.fixtures import TABLE_BELOW_HOME
from puma_uncertainty.velocity_profile.impact import calibrate, scatter_ratio

__all__ = ["CALIBRATION", "CALIBRATION_SPEEDS", "CALIBRATION_SIM", "HELD_OUT_SPEEDS", "impact_trials",
           "in_process_trials"]

# The impact calibration: puma_sim's defaults (config/puma_sim.yaml) in compliant mode, the table
# height scattered by 1 mm so that contact falls at every phase of the control and publishing
# loops, control noise off (the speed at contact is the commanded one).
CALIBRATION_SPEEDS = (0.02, 0.035, 0.05, 0.065, 0.08, 0.1, 0.12)
HELD_OUT_SPEEDS = (0.0275, 0.0575, 0.09)   # [m/s] between the calibration speeds: the model's check
FIT_SEED, HELD_OUT_SEED = 7, 8             # the trials' seeds: protocols.simulator.trial_seed(seed, k)
CALIBRATION_SIM: dict[str, Any] = {"compliant": True, "real_time_factor": 0.0, "sigma_w0": 0.001, "sigma_m": 0.0,
                                   "seed": 7}
# The suite's protocol (TrialProtocol defaults, config/planner.yaml's target force); the peak
# comes within ~50 ms of the contact, so a short hold loses nothing.
CALIBRATION = TrialProtocol(trials=1, tau_max=10.0, f_max=1e3, target_force=5.0, contact_threshold=2.0,
                            hold_time=0.1)
DISTANCE = TABLE_BELOW_HOME   # home tool0 to the nominal table top [m] (config/puma_sim.yaml)


@contextlib.contextmanager
def impact_trials(sim: Mapping[str, Any], ros: bool = False) -> Iterator[Callable[[Any, Any, Any], TrialRecord]]:
    """``trial(profile, direction, seed)`` of :data:`CALIBRATION` on puma_sim (config/puma_sim.yaml
    and ``sim``), in process or (``ros``) through the node, the same outcomes for a seed; the guard
    armed per direction."""
    if ros:
        admittance = float({**base_parameters(), **sim}["admittance"])
        with ros_session(sim, None) as session:
            client = VelocityProfileClient(session.node, CALIBRATION, admittance)
            try:
                yield client.trial
            finally:
                client.close()
        return
    with in_process_trials(sim, CALIBRATION) as trial:
        yield trial


@contextlib.contextmanager
def in_process_trials(sim: Mapping[str, Any],
                      protocol: TrialProtocol) -> Iterator[Callable[[Any, Any, Any], TrialRecord]]:
    """``trial(profile, direction, seed)``: :func:`~puma_uncertainty.protocols.velocity_profile.
    run_trial` of ``protocol`` on puma_sim in process (``campaigns.simulators.trial_simulator``) with
    the parameters ``sim`` over puma_sim's file (its admittance, the tool's weight as the free reading), the guard armed
    per direction: the outcomes the node gives for the same seed."""
    with trial_simulator(sim, streams=("wrist_wrench", "tool_pose")) as local:
        approach = GuardedApproach(float(local.values["admittance"]), free_force=free_force(local.spec.tool_mass))
        period = 1.0 / float(local.get_parameters(["publish_rate"])["publish_rate"])
        armed: list[dict] = []

        def trial(profile: Any, direction: Any, seed: int | None = None) -> TrialRecord:
            settings = approach.guard_parameters(protocol, direction)
            if settings not in armed[-1:]:
                local.set_parameters(settings)
                armed.append(settings)
            return run_trial(local, profile, direction, protocol, approach, period, seed)

        yield trial


def calibrate_main(repetitions: int = 40, held_out_repetitions: int = 40, ros: bool = False) -> int:
    """Measure impacts at CALIBRATION_SPEEDS, print the fitted coefficients, then the scatter
    ratio on them and on impacts at HELD_OUT_SPEEDS (module docstring)."""
    start = time.monotonic()
    with impact_trials(CALIBRATION_SIM, ros) as trial:
        data = measure_impacts(trial, CALIBRATION_SPEEDS, repetitions, DISTANCE, seed=FIT_SEED)
        held = measure_impacts(trial, HELD_OUT_SPEEDS, held_out_repetitions, DISTANCE, seed=HELD_OUT_SEED)
    wall = time.monotonic() - start
    model = calibrate(data[:, 0], data[:, 1], heteroscedastic=True)
    for rows in (data, held):
        for v in np.unique(rows[:, 0]):
            peaks = rows[rows[:, 0] == v, 1]
            print(f"v = {v:.4f} m/s: n = {peaks.size}, mean {peaks.mean():.2f} N, std {peaks.std(ddof=1):.2f} N "
                  f"(model {float(model.peak_force(v)):.2f} +- {float(model.scatter(v)):.2f} N)")
    print(f"{len(data)} + {len(held)} impacts in {wall:.0f} s wall ({'through ROS' if ros else 'in process'})")
    print(f"scatter ratio: {scatter_ratio(model, data[:, 0], data[:, 1]):.3f} on the {len(data)} fitted impacts, "
          f"{scatter_ratio(model, held[:, 0], held[:, 1]):.3f} on the {len(held)} held out")
    print(f"    velocity_profile.impact_gain: {model.gain:.1f}")
    print(f"    velocity_profile.impact_offset: {model.offset:.2f}")
    print(f"    velocity_profile.impact_noise: {model.noise:.2f}")
    print(f"    velocity_profile.impact_noise_slope: {model.noise_slope:.1f}")
    np.savetxt(sys.stdout, np.vstack([data, held]), fmt="%.5f", header="speed [m/s], peak [N], contact time [s]")
    return 0


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:] if a != "--ros"]
    raise SystemExit(calibrate_main(*args[:2], ros="--ros" in sys.argv[1:]))
