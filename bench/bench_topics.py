"""Topic throughput: joint_states at 1 kHz from puma_sim to a subscriber in another process.

puma_sim runs as its own process in real-time mode with joint_states at 1 kHz (sim time); this
process subscribes for ``duration`` wall seconds. The received fraction counts distinct stamps
against the stamps the simulation must have published between the first and the last one seen.
puma_sim stamps with simulation time, so the latency from stamp to receipt is measured up to a
constant: the smallest observed (receipt - stamp) is taken as zero and the percentiles are of the
excess over it (transport delay and jitter, the part a subscriber feels).
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import line

RATE = 1000.0


def _measure(duration: float) -> dict[str, float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from puma_uncertainty.clients.processes import NodeProcess
    from puma_uncertainty.ros.dds import apply_dds_profile
    from puma_uncertainty.ros.qos import SENSOR_STREAM

    apply_dds_profile()
    logs = Path(tempfile.mkdtemp(prefix="bench_topics_"))
    sim = NodeProcess("puma_sim", "puma_uncertainty.nodes.puma_sim", logs / "puma_sim.log",
                      {"joint_state_rate": RATE, "real_time_factor": 1.0, "publish_rate": 100.0})
    sim.start()
    rclpy.init()
    node = rclpy.create_node("bench_joint_states_subscriber")
    stamps: list[int] = []
    received: list[float] = []

    def on_message(msg: JointState) -> None:
        received.append(time.time())
        stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    node.create_subscription(JointState, "joint_states", on_message, SENSOR_STREAM)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60.0
        while not stamps and time.monotonic() < deadline:  # start-up: wait for the first message
            executor.spin_once(timeout_sec=0.1)
        stamps.clear()
        received.clear()
        end = time.monotonic() + duration
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        sim.stop(grace=15.0)
    if len(stamps) < 2:
        return {"joint_states_received_fraction": 0.0}
    unique = np.unique(np.array(stamps, dtype=np.int64))
    expected = round((unique[-1] - unique[0]) * 1e-9 * RATE) + 1
    stamp_s = np.array(stamps, dtype=float) * 1e-9
    excess = np.array(received) - stamp_s
    excess -= excess.min()
    p50, p90, p99 = np.percentile(excess, [50, 90, 99]) * 1e3
    return {
        "joint_states_received_fraction": len(unique) / expected,
        "joint_states_rate_hz": len(unique) / max(duration, 1e-9),
        "joint_states_latency_excess_p50_ms": float(p50),
        "joint_states_latency_excess_p90_ms": float(p90),
        "joint_states_latency_excess_p99_ms": float(p99),
    }


def run(tiny: bool = False) -> dict[str, float]:
    duration = 1.0 if tiny else 30.0
    out = _measure(duration)
    line("joint_states_received_fraction", out["joint_states_received_fraction"], "",
         f"distinct stamps over {duration:.0f} s at {RATE:.0f} Hz, another process")
    for key in ("joint_states_rate_hz", "joint_states_latency_excess_p50_ms",
                "joint_states_latency_excess_p90_ms", "joint_states_latency_excess_p99_ms"):
        if key in out:
            line(key, out[key])
    return out


if __name__ == "__main__":
    run(tiny="--tiny" in sys.argv)
