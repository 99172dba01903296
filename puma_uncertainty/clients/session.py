"""puma_sim (and the planner) as child processes with a client node: the trials through ROS of the
tests, the impact calibration (``--ros``) and the campaigns' cross-check.

``with ros_session(sim_params, planner_params) as session:`` starts ``puma_sim`` and ``planner``
as :class:`~.processes.NodeProcess` es (config/<name>.yaml and ``-p k:=v`` overrides, each in its
own process group, output in a temporary log), an rclpy context with a client node spun by an
executor thread, waits until the services are up, and on exit stops everything.
``session.node`` is the client node.
"""
from __future__ import annotations

import contextlib
import tempfile
import time
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from nav_msgs.srv import GetPlan
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

from puma_uncertainty.clients.processes import NodeProcess
from puma_uncertainty.paths import node_params_file
from puma_uncertainty.ros.dds import apply_dds_profile
from puma_uncertainty.ros.spinning import spin_in_thread

__all__ = ["RosSession", "ros_session"]


@dataclass
class RosSession:
    node: Any
    context: Any
    processes: dict[str, NodeProcess]


@contextlib.contextmanager
def ros_session(sim: Mapping[str, Any], planner: Mapping[str, Any] | None = None, params_files: bool = True,
                timeout: float = 60.0) -> Iterator[RosSession]:
    """puma_sim (+ planner unless ``planner`` is None) and a client node (module docstring)."""
    apply_dds_profile()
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
