"""Offline estimate of a bag against just reading and deserializing its two topics with rosbags.

The bag: the paper's 720 lines (16 directions x 3 places x 15 runs) simulated at the core level
(``protocols.control.simulate``), poses at 100 Hz and the command re-sent every 10 ms
as a driver streams it (TwistStamped), written as MCAP: about 270,000 messages.

Baseline: rosbags' reader and its Jazzy typestore's ``deserialize_cdr`` over every message of the
two topics.  Estimate: ``estimation.offline.run_bag`` (the CLI's path, rest found from the data),
which reads the same messages and fits.  Times are CPU seconds of this process (``process_time``:
the machine's other load does not enter the ratio), median of ``repeats``; wall seconds printed too.

Goals: ``estimate_read_ratio`` <= 2 and ``estimate_cpu_s`` < 5 (the main job's bag is smaller).
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from common import line

RATE = 100.0  # Hz, poses and commands


def _write_bag(path: Path, n_runs: int) -> int:
    from rosbags.typesys import Stores, get_typestore

    from puma_uncertainty.bag.writer import BagWriter
    from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

    ex = simulate(ControlUncertaintyProtocol(n_runs=n_runs), 2.54e-4, 1.4e-3, np.random.default_rng(0), rate=RATE)
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    # the command in force re-sent every 10 ms, from the first pose to the last
    grid = np.arange(ex.pose_times[0], ex.pose_times[-1], 1.0 / RATE)
    index = np.searchsorted(ex.command_times, grid, side="right") - 1
    velocity = np.where(index[:, None] >= 0, ex.command_velocities[np.maximum(index, 0)], 0.0)

    def header(n: int):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=n // 10**9, nanosec=n % 10**9),
                                        frame_id="base_link")

    def vec(x, kind="Vector3"):
        return T[f"geometry_msgs/msg/{kind}"](x=float(x[0]), y=float(x[1]), z=float(x[2]))

    records = []
    zero = vec((0.0, 0.0, 0.0))
    for t, v in zip(grid, velocity):
        n = int(round(t * 1e9))
        msg = T["geometry_msgs/msg/TwistStamped"](header=header(n), twist=T["geometry_msgs/msg/Twist"](
            linear=vec(v), angular=zero))
        records.append((n, 0, store.serialize_cdr(msg, "geometry_msgs/msg/TwistStamped")))
    quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    for t, p in zip(ex.pose_times, ex.pose_positions):
        n = int(round(t * 1e9))
        pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
            position=vec(p, "Point"), orientation=quat), covariance=np.zeros(36))
        msg = T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=header(n), pose=pose)
        records.append((n, 1, store.serialize_cdr(msg, "geometry_msgs/msg/PoseWithCovarianceStamped")))
    records.sort(key=lambda r: (r[0], r[1]))
    topics = ("/cmd_vel", "/tool_pose")
    with BagWriter(path, "mcap") as bag:
        bag.add_topic(topics[0], "geometry_msgs/msg/TwistStamped")
        bag.add_topic(topics[1], "geometry_msgs/msg/PoseWithCovarianceStamped")
        for n, kind, data in records:
            bag.write(topics[kind], bytes(data), n)
    return len(records)


def _read_and_deserialize(path: Path) -> int:
    """The baseline: rosbags alone, every message of the two topics deserialized."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    n = 0
    with Reader(path) as reader:
        connections = [c for c in reader.connections if c.topic in ("/cmd_vel", "/tool_pose")]
        for connection, _, data in reader.messages(connections=connections):
            store.deserialize_cdr(data, connection.msgtype)
            n += 1
    return n


def _estimate(path: Path) -> int:
    from puma_uncertainty.estimation.estimator import EstimatorConfig
    from puma_uncertainty.estimation.offline import run_bag

    return run_bag(path, config=EstimatorConfig(rest_detection="data")).estimate.n_runs


def _cpu(fn, repeats: int) -> tuple[float, float]:
    cpu, wall = [], []
    for _ in range(repeats):
        c, w = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return statistics.median(cpu), statistics.median(wall)


def run(tiny: bool = False) -> dict[str, float]:
    n_runs, repeats = (1, 1) if tiny else (15, 3)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        n_messages = _write_bag(bag, n_runs)
        _estimate(bag)  # imports (scipy) and the page cache warm, for both
        read_cpu, read_wall = _cpu(lambda: _read_and_deserialize(bag), repeats)
        est_cpu, est_wall = _cpu(lambda: _estimate(bag), repeats)
    ratio = est_cpu / read_cpu
    line("estimate_bag_messages", n_messages, "", f"{48 * n_runs} lines, {RATE:g} Hz commands and poses")
    line("estimate_read_cpu_s", read_cpu, "s", f"rosbags read + deserialize, wall {read_wall:.3g} s")
    line("estimate_cpu_s", est_cpu, "s", f"offline.run_bag, wall {est_wall:.3g} s; goal < 5")
    line("estimate_read_ratio", ratio, "", "estimate / (read + deserialize), CPU; goal <= 2")
    return {"estimate_bag_messages": float(n_messages), "estimate_read_cpu_s": read_cpu,
            "estimate_cpu_s": est_cpu, "estimate_read_ratio": ratio}


if __name__ == "__main__":
    run()
