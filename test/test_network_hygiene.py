"""No DDS socket of the project's processes is bound to anything but loopback (default profile)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

NODES = ["puma_sim", "uncertainty_estimator", "planner", "recorder"]


def _udp_sockets(proc: psutil.Process) -> list:
    sockets = []
    for p in [proc, *proc.children(recursive=True)]:
        try:
            sockets += [c for c in p.net_connections(kind="inet") if c.laddr]
        except psutil.NoSuchProcess:
            pass
    return sockets


@pytest.mark.parametrize("node", NODES)
def test_node_binds_loopback_only(node: str, tmp_path) -> None:
    env = dict(os.environ)
    # The default: whatever the caller had, the node applies the loopback profile itself.
    for name in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "PUMA_UNCERTAINTY_DDS",
                 "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env.pop(name, None)
    args = [sys.executable, "-m", f"puma_uncertainty.nodes.{node}"]
    if node == "recorder":
        args += ["--ros-args", "-p", f"output:={tmp_path / 'bag'}"]
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        ps = psutil.Process(proc.pid)
        deadline = time.monotonic() + 30.0
        sockets: list = []
        # Participants open their sockets at start-up; wait until they stop appearing.
        while time.monotonic() < deadline and proc.poll() is None:
            now = _udp_sockets(ps)
            if now and len(now) == len(sockets):
                break
            sockets = now
            time.sleep(1.0)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        sockets = _udp_sockets(ps)
        assert sockets, f"{node} opened no socket: is DDS running?"
        outside = [s for s in sockets if s.laddr.ip not in ("127.0.0.1", "::1")]
        assert not outside, f"{node} bound outside loopback: {outside}"
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


_PUBLISHER = """
import sys, time
from puma_uncertainty.ros.dds import apply_dds_profile
apply_dds_profile()
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node("shm_publisher")
pub = node.create_publisher(Float64MultiArray, "/shm_check", QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
print("matched", flush=True)
sys.stdin.readline()
for i in range(int(sys.argv[1])):
    pub.publish(Float64MultiArray(data=[float(i)] * 36))
pub.wait_for_all_acked()
print("done", flush=True)
sys.stdin.readline()
"""


def _udp_datagrams() -> int:
    with open("/proc/net/snmp") as f:
        rows = [line.split() for line in f if line.startswith("Udp:")]
    return int(rows[1][rows[0].index("InDatagrams")])


def test_user_data_between_processes_goes_through_shared_memory() -> None:
    # The profile's user-data locators must include shared memory: over UDP loopback every sample
    # is a datagram (and under load a full receive buffer drops them, to be repaired).
    rclpy = pytest.importorskip("rclpy")
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from puma_uncertainty.ros.dds import apply_dds_profile

    n = 3000
    apply_dds_profile()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("shm_subscriber", context=context)
    got = []
    node.create_subscription(Float64MultiArray, "/shm_check", lambda m: got.append(m.data[0]),
                             QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    proc = subprocess.Popen([sys.executable, "-c", _PUBLISHER, str(n)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        assert proc.stdout.readline().strip() == "matched"
        before = _udp_datagrams()
        proc.stdin.write("\n")
        proc.stdin.flush()
        while len(got) < n and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert proc.stdout.readline().strip() == "done"
        datagrams = _udp_datagrams() - before
        assert len(got) == n
        assert datagrams < n / 10, f"{datagrams} UDP datagrams for {n} samples: user data is not in shared memory"
    finally:
        proc.stdin.write("\n")
        proc.stdin.close()
        proc.wait(timeout=15)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
