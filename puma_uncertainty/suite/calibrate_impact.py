"""The impact model's calibration (config/planner.yaml), and puma_sim + planner as child processes
with a client node for the velocity-profile trials through ROS (the tests, ``--ros``).

``with ros_session(sim_params, planner_params) as session:`` starts ``puma_sim`` and ``planner``
as :class:`~.processes.NodeProcess` es (config/<name>.yaml and ``-p k:=v`` overrides, each in its
own process group, output in a temporary log), an rclpy context with a client node spun by an
executor thread, waits until the services are up, and on exit stops everything.
``session.node`` is the client node.

Calibration (``python -m puma_uncertainty.suite.calibrate_impact [REPETITIONS [HELD_OUT_REPETITIONS]] [--ros]``): impacts
at ``CALIBRATION_SPEEDS`` on puma_sim in process (``transport.in_process.InProcessSim``: the same
trial outcomes as through the node, much faster; ``--ros``: through the node), Gaussian maximum
likelihood (``velocity_profile.impact.calibrate``, heteroscedastic), printed as the
``velocity_profile.impact_*`` values of ``nodes/parameter_files.CONFIGURED``; then impacts at the
``HELD_OUT_SPEEDS`` between them, and the model's scatter ratio (``impact.scatter_ratio``: rms of
the standardized residuals, 1 when the scatter is right) on both.
"""
from __future__ import annotations

import contextlib
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from puma_uncertainty.protocols.velocity_profile import (GuardedApproach, TrialProtocol, TrialRecord, free_force,
                                                         measure_impacts, run_trial)
from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.suite.processes import NodeProcess

__all__ = ["CALIBRATION", "CALIBRATION_SPEEDS", "CALIBRATION_SIM", "HELD_OUT_SPEEDS", "RosSession", "impact_trials",
           "in_process_trials", "ros_session"]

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
DISTANCE = 0.1   # home tool0 to the nominal table top [m] (config/puma_sim.yaml)


@dataclass
class RosSession:
    node: Any
    context: Any
    processes: dict[str, NodeProcess]


@contextlib.contextmanager
def ros_session(sim: Mapping[str, Any], planner: Mapping[str, Any] | None = None, params_files: bool = True,
                timeout: float = 60.0) -> Iterator[RosSession]:
    """puma_sim (+ planner unless ``planner`` is None) and a client node (module docstring)."""
    from puma_uncertainty.ros.dds import apply_dds_profile

    apply_dds_profile()
    import rclpy
    from nav_msgs.srv import GetPlan
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    from puma_uncertainty.ros.spinning import spin_in_thread

    logdir = Path(tempfile.mkdtemp(prefix="vp_ros_"))
    procs: dict[str, NodeProcess] = {}
    context = rclpy.Context()
    executor = thread = node = None
    try:
        for name, params in (("puma_sim", sim), ("planner", planner)):
            if params is None:
                continue
            procs[name] = NodeProcess(name, f"puma_uncertainty.nodes.{name}", logdir / f"{name}.log", params,
                                      node_params_file(name) if params_files else None)
            procs[name].start()
        rclpy.init(context=context)
        node = rclpy.create_node(f"vp_client_{uuid.uuid4().hex[:8]}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        thread = spin_in_thread(executor)
        waits = [node.create_client(Trigger, "/puma_sim/reset")]
        if planner is not None:
            waits.append(node.create_client(GetPlan, "/planner/plan_velocity_profile"))
        deadline = time.monotonic() + timeout
        for cli in waits:
            while not cli.wait_for_service(timeout_sec=0.5):
                dead = [n for n, p in procs.items() if not p.alive()]
                if dead or time.monotonic() > deadline:
                    why = "; ".join(f"{n}: {procs[n].log_tail()}" for n in (dead or procs))
                    raise RuntimeError(f"nodes not ready ({cli.srv_name}): {why}")
            node.destroy_client(cli)
        yield RosSession(node, context, procs)
    finally:
        for proc in procs.values():
            proc.stop(grace=5.0)
        if executor is not None:
            executor.shutdown(timeout_sec=5.0)
        if thread is not None:
            thread.join(timeout=10.0)
        if node is not None:
            node.destroy_node()
        with contextlib.suppress(Exception):
            rclpy.shutdown(context=context)


@contextlib.contextmanager
def impact_trials(sim: Mapping[str, Any], ros: bool = False) -> Iterator[Callable[[Any, Any, Any], TrialRecord]]:
    """``trial(profile, direction, seed)`` of :data:`CALIBRATION` on puma_sim (config/puma_sim.yaml
    and ``sim``), in process or (``ros``) through the node, the same outcomes for a seed; the guard
    armed per direction."""
    if ros:
        from puma_uncertainty.clients.velocity_profile import VelocityProfileClient

        admittance = float({**read_params_file(node_params_file("puma_sim"), "puma_sim"), **sim}["admittance"])
        with ros_session(sim, None) as session:
            client = VelocityProfileClient(session.node, CALIBRATION, admittance)
            try:
                yield client.trial
            finally:
                client.close()
        return
    with in_process_trials({**read_params_file(node_params_file("puma_sim"), "puma_sim"), **sim},
                           CALIBRATION) as trial:
        yield trial


@contextlib.contextmanager
def in_process_trials(sim: Mapping[str, Any],
                      protocol: TrialProtocol) -> Iterator[Callable[[Any, Any, Any], TrialRecord]]:
    """``trial(profile, direction, seed)``: :func:`~puma_uncertainty.protocols.velocity_profile.
    run_trial` of ``protocol`` on puma_sim in process (``transport.in_process.InProcessSim``) with
    the parameters ``sim`` (its admittance, the tool's weight as the free reading), the guard armed
    per direction: the outcomes the node gives for the same seed."""
    from puma_uncertainty.transport.in_process import InProcessSim

    with InProcessSim(sim, streams=("wrist_wrench", "tool_pose")) as local:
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
    import numpy as np

    from puma_uncertainty.velocity_profile.impact import calibrate, scatter_ratio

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
