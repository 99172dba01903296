"""puma_sim + planner as child processes and a client node, for the velocity-profile trials
through ROS (the test, and the impact calibration of config/planner.yaml).

``with ros_session(sim_params, planner_params) as session:`` starts ``puma_sim`` and ``planner``
(``sys.executable -m puma_uncertainty.nodes.<name> --ros-args [--params-file config/<name>.yaml]
-p k:=v ...``, each in its own process group, output in a temporary log), an rclpy context with
a client node spun by an executor thread, waits until the services are up, and on exit shuts
everything down (SIGINT, then SIGKILL of the process group).  ``session.node`` is the client node.

Calibration (``python -m puma_uncertainty.experiments.velocity_profile_ros``): impacts at
``CALIBRATION_SPEEDS`` through the node, least squares (``velocity_profile.impact.calibrate``,
heteroscedastic), printed as the ``velocity_profile.impact_*`` lines of config/planner.yaml.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from puma_uncertainty.experiments.velocity_profile import TrialProtocol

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


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_text(v) for v in value) + "]"
    return str(value)


def _params_file(name: str) -> Path | None:
    try:
        from puma_uncertainty.paths import share_dir

        path = share_dir() / "config" / f"{name}.yaml"
    except FileNotFoundError:
        return None
    return path if path.is_file() else None


@dataclass
class RosSession:
    node: Any
    context: Any
    processes: dict[str, subprocess.Popen]
    logs: dict[str, Path]

    def log(self, name: str) -> str:
        try:
            return self.logs[name].read_text(errors="replace")
        except OSError:
            return ""


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    for signum, grace in ((signal.SIGINT, 5.0), (signal.SIGKILL, 5.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signum)
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue


@contextlib.contextmanager
def ros_session(sim: Mapping[str, Any], planner: Mapping[str, Any] | None = None, params_files: bool = True,
                timeout: float = 60.0) -> Iterator[RosSession]:
    """puma_sim (+ planner unless ``planner`` is None) and a client node (module docstring)."""
    from puma_uncertainty.ros.dds import apply_dds_profile

    apply_dds_profile()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from puma_uncertainty.ros.spinning import spin_in_thread

    logdir = Path(tempfile.mkdtemp(prefix="vp_ros_"))
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    context = rclpy.Context()
    executor = thread = node = None
    try:
        for name, params in (("puma_sim", sim), ("planner", planner)):
            if params is None:
                continue
            cmd = [sys.executable, "-m", f"puma_uncertainty.nodes.{name}", "--ros-args"]
            pfile = _params_file(name) if params_files else None
            if pfile is not None:
                cmd += ["--params-file", str(pfile)]
            for key, value in params.items():
                cmd += ["-p", f"{key}:={_text(value)}"]
            logs[name] = logdir / f"{name}.log"
            with logs[name].open("wb") as out:
                procs[name] = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                               start_new_session=True)
        rclpy.init(context=context)
        node = rclpy.create_node(f"vp_client_{uuid.uuid4().hex[:8]}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        thread = spin_in_thread(executor)
        session = RosSession(node, context, procs, logs)
        from std_srvs.srv import Trigger
        from nav_msgs.srv import GetPlan

        waits = [node.create_client(Trigger, "/puma_sim/reset")]
        if planner is not None:
            waits.append(node.create_client(GetPlan, "/planner/plan_velocity_profile"))
        deadline = time.monotonic() + timeout
        for cli in waits:
            while not cli.wait_for_service(timeout_sec=0.5):
                dead = [n for n, p in procs.items() if p.poll() is not None]
                if dead or time.monotonic() > deadline:
                    why = "; ".join(f"{n}: {session.log(n)[-800:]}" for n in (dead or procs))
                    raise RuntimeError(f"nodes not ready ({cli.srv_name}): {why}")
            node.destroy_client(cli)
        yield session
    finally:
        for proc in procs.values():
            _stop(proc)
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

    from puma_uncertainty.experiments.velocity_profile_client import VelocityProfileClient, measure_impacts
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
