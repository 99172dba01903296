"""No DDS socket of the project's processes is bound to anything but loopback (default profile)."""
from __future__ import annotations

import os

import psutil
import pytest
from ros_helpers import RosSession, wait_until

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
def test_node_binds_loopback_only(node: str, node_processes, tmp_path) -> None:
    env = dict(os.environ)
    # The default: whatever the caller had, the node applies the loopback profile itself.
    for name in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "PUMA_UNCERTAINTY_DDS",
                 "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env.pop(name, None)
    proc = node_processes.start(node, {"output": str(tmp_path / "bag")} if node == "recorder" else {}, env=env)
    ps = psutil.Process(proc.pid)
    # its participant opens its transports at once, then is announced: sockets, then in the graph
    # (a node of that name in the graph alone could be a previous test's, still shutting down)
    wait_until(lambda: _udp_sockets(ps), 60.0, f"{node}'s sockets (is DDS running?)", [proc])
    with RosSession("hygiene_probe") as session:
        session.wait_for_node(node, 60.0, proc)
    sockets = _udp_sockets(ps)
    outside = [s for s in sockets if s.laddr.ip not in ("127.0.0.1", "::1")]
    assert not outside, f"{node} bound outside loopback: {outside}"
