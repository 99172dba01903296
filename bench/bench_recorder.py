"""The recorder's CPU with and without the transforms it computes (/tf, /tf_static), at 1 kHz joint states.

puma_sim runs as its own process in real-time mode with joint_states (and ground_truth/joint_states)
at 1 kHz and its poses, wrenches and clock at 100 Hz, as in bench_topics; a recorder process records
every topic for ``duration`` s, with ``tf:=false`` (the baseline), with the default ``tf_rate``
(50 Hz of /tf) and with ``tf_rate:=0`` (a /tf per joint state: 1 kHz).  Its CPU time (user + system,
/proc/<pid>/stat) over the window, after a warm-up, is divided by the baseline's of the same round;
rounds alternate the three so that a neighbour's load falls on all of them.  The ratio is of the
CPU time per message received in the window (from the bag's record times), so that a simulator
slowed by a loaded machine does not count as a cheaper recorder; the median over the rounds is
reported.  In process, the transforms' own cost per joint state (parse, kinematics,
TFMessage bytes, the bag write) is timed on a burst of 10.
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from common import line, spread

RATE = 1000.0
CONFIGS = {"off": {"tf": False}, "tf": {"tf": True}, "every": {"tf": True, "tf_rate": 0.0}}


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _wait_for(condition, what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError(f"bench_recorder: gave up waiting for {what}")
        time.sleep(0.1)


def _received(bag: Path, start_ns: int, end_ns: int) -> int:
    """Messages the recorder received (its bag's records, the computed /tf left out) in the window."""
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        chosen = [c for c in reader.connections if c.topic not in ("/tf", "/tf_static")]
        return sum(1 for _ in reader.messages(connections=chosen, start=start_ns, stop=end_ns))


def _recorder_cpu(logs: Path, name: str, parameters: dict, warmup: float, duration: float) -> tuple[float, float]:
    """The recorder's CPU fraction of one core over ``duration`` s, and its CPU time per message it
    received then [s] (puma_sim may not keep its 1 kHz on a loaded machine: per message compares)."""
    from puma_uncertainty.clients.processes import NodeProcess

    recorder = NodeProcess(f"recorder_{name}", "puma_uncertainty.nodes.recorder", logs / f"{name}.log",
                           {"output": str(logs / name), "discovery_period": 0.5, **parameters})
    recorder.start()
    try:
        _wait_for(lambda: "recording /joint_states" in recorder.log_text() or not recorder.alive(),
                  "the recorder's subscription to /joint_states")
        time.sleep(warmup)
        start, t0, start_ns = _cpu_seconds(recorder.proc.pid), time.monotonic(), time.time_ns()
        time.sleep(duration)
        used, wall, end_ns = _cpu_seconds(recorder.proc.pid) - start, time.monotonic() - t0, time.time_ns()
    finally:
        recorder.stop(grace=15.0)
    return used / wall, used / max(_received(logs / name, start_ns, end_ns), 1)


def _in_process_us(states: int = 2000) -> dict[str, float]:
    """µs per joint state of bag.transforms alone (parse, kinematics, bytes, write), bursts of 10."""
    import numpy as np
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from puma_uncertainty.bag.transforms import BagTransforms
    from puma_uncertainty.bag.writer import BagWriter
    from puma_uncertainty.robot.arms import resolve_arm
    from puma_uncertainty.ros.robot_description import robot_description

    spec = resolve_arm("puma560")
    rng = np.random.default_rng(0)
    data = []
    for i in range(states):
        msg = JointState(name=list(spec.joint_names), position=rng.uniform(-1, 1, 6).tolist())
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, 1_000_000_000)
        data.append(serialize_message(msg))
    out = {}
    for key, rate in (("tf_us_per_joint_state", 50.0), ("tf_every_us_per_joint_state", 0.0)):
        with tempfile.TemporaryDirectory() as tmp:
            writer = BagWriter(Path(tmp) / "bag")
            transforms = BagTransforms(writer, print, rate=rate)
            transforms.message("/robot_description", serialize_message(String(data=robot_description(spec))))
            start = time.perf_counter()
            for i, raw in enumerate(data):
                transforms.message("/joint_states", raw)
                if i % 10 == 9:
                    transforms.flush(i)
            out[key] = (time.perf_counter() - start) / states * 1e6
            writer.close()
    return out


def run(tiny: bool = False) -> dict[str, float]:
    from puma_uncertainty.clients.processes import NodeProcess

    rounds, warmup, duration = (1, 0.5, 1.0) if tiny else (3, 3.0, 20.0)
    logs = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    sim = NodeProcess("puma_sim", "puma_uncertainty.nodes.puma_sim", logs / "puma_sim.log",
                      {"joint_state_rate": RATE, "real_time_factor": 1.0, "publish_rate": 100.0})
    sim.start()
    cpu: dict[str, list[float]] = {name: [] for name in CONFIGS}
    per_message: dict[str, list[float]] = {name: [] for name in CONFIGS}
    try:
        for r in range(rounds):
            for name, parameters in CONFIGS.items():
                fraction, each = _recorder_cpu(logs, f"{name}_{r}", parameters, warmup, duration)
                cpu[name].append(fraction)
                per_message[name].append(each)
    finally:
        sim.stop(grace=15.0)
    ratio, ratio_spread = spread([t / o for t, o in zip(per_message["tf"], per_message["off"])])
    every, every_spread = spread([t / o for t, o in zip(per_message["every"], per_message["off"])])
    out = {"recorder_cpu_no_tf": statistics.median(cpu["off"]),
           "recorder_cpu_tf": statistics.median(cpu["tf"]),
           "recorder_cpu_tf_every": statistics.median(cpu["every"]),
           "recorder_us_per_message_no_tf": statistics.median(per_message["off"]) * 1e6,
           "recorder_tf_cpu_ratio": ratio, "recorder_tf_every_cpu_ratio": every}
    out.update(_in_process_us(200 if tiny else 5000))
    line("recorder_tf_cpu_ratio", ratio, "", f"recorder CPU per received message with /tf at 50 Hz over without, "
                                             f"1 kHz joint states, median of {rounds}, half-range {ratio_spread:.3f}")
    line("recorder_tf_every_cpu_ratio", every, "", f"the same with a /tf per joint state (tf_rate 0), half-range "
                                                   f"{every_spread:.3f}")
    for key in ("recorder_cpu_no_tf", "recorder_cpu_tf", "recorder_cpu_tf_every"):
        line(key, out[key], "cores", "CPU time / wall time of the recorder process")
    line("recorder_us_per_message_no_tf", out["recorder_us_per_message_no_tf"], "us", "its CPU per message, no /tf")
    line("tf_us_per_joint_state", out["tf_us_per_joint_state"], "us", "bag.transforms in process, tf_rate 50")
    line("tf_every_us_per_joint_state", out["tf_every_us_per_joint_state"], "us", "the same, tf_rate 0")
    return out


if __name__ == "__main__":
    sys.exit(0 if run(tiny="--tiny" in sys.argv) else 1)
