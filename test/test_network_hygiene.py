"""No DDS socket of the project's processes is bound to anything but loopback (default profile)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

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
