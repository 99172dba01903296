"""puma_sim + planner as child processes and a client node, for the velocity-profile trials
through ROS (the test, and the impact calibration of config/planner.yaml).

``with ros_session(sim_params, planner_params) as session:`` starts ``puma_sim`` and ``planner``
as :class:`~.processes.NodeProcess` es (config/<name>.yaml and ``-p k:=v`` overrides, each in its
own process group, output in a temporary log), an rclpy context with a client node spun by an
executor thread, waits until the services are up, and on exit stops everything.
``session.node`` is the client node.

Calibration (``python -m puma_uncertainty.suite.calibrate_impact``): impacts at
``CALIBRATION_SPEEDS`` through the node, least squares (``velocity_profile.impact.calibrate``,
heteroscedastic), printed as the ``velocity_profile.impact_*`` lines of config/planner.yaml.
"""
from __future__ import annotations

import contextlib
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from puma_uncertainty.suite.processes import NodeProcess, node_params_file
from puma_uncertainty.protocols.velocity_profile import TrialProtocol

__all__ = ["CALIBRATION", "CALIBRATION_SPEEDS", "CALIBRATION_SIM", "RosSession", "ros_session"]

# The impact calibration: puma_sim's defaults (config/puma_sim.yaml) in compliant mode, the table
# height scattered by 1 mm so that contact falls at every phase of the control and publishing
# loops, control noise off (the speed at contact is the commanded one).
CALIBRATION_SPEEDS = (0.02, 0.035, 0.05, 0.065, 0.08, 0.1, 0.12)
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


def calibrate_main(repetitions: int = 8) -> int:
    """Measure impacts through the node at CALIBRATION_SPEEDS and print the fitted coefficients."""
    import numpy as np

    from puma_uncertainty.clients.velocity_profile import VelocityProfileClient, measure_impacts
    from puma_uncertainty.velocity_profile.impact import calibrate

    with ros_session(CALIBRATION_SIM, None) as session:
        client = VelocityProfileClient(session.node, CALIBRATION, 1e-3)
        start = time.monotonic()
        try:
            data = measure_impacts(client, CALIBRATION_SPEEDS, repetitions, DISTANCE)
        finally:
            client.close()
        wall = time.monotonic() - start
    model = calibrate(data[:, 0], data[:, 1], heteroscedastic=True)
    for v in CALIBRATION_SPEEDS:
        peaks = data[data[:, 0] == v, 1]
        print(f"v = {v:.3f} m/s: n = {peaks.size}, mean {peaks.mean():.2f} N, std {peaks.std(ddof=1):.2f} N, "
              f"range {peaks.min():.2f}..{peaks.max():.2f} N")
    print(f"{len(data)} impacts in {wall:.0f} s wall")
    print(f"    velocity_profile.impact_gain: {model.gain:.1f}")
    print(f"    velocity_profile.impact_offset: {model.offset:.2f}")
    print(f"    velocity_profile.impact_noise: {model.noise:.2f}")
    print(f"    velocity_profile.impact_noise_slope: {model.noise_slope:.1f}")
    np.savetxt(sys.stdout, data, fmt="%.5f", header="speed [m/s], peak [N], contact time [s]")
    return 0


if __name__ == "__main__":
    raise SystemExit(calibrate_main(int(sys.argv[1]) if len(sys.argv) > 1 else 8))
