"""What a suite step is and gets, and the small ROS helpers the steps share.

A step is any object with ``name``, ``nodes`` (the shared nodes it needs), ``node_parameters(options)``
(overrides it needs at their start), optionally ``own_nodes(options)`` (nodes started for it alone,
e.g. the control experiment's simulators in namespaces ``sim_<i>``; stopped when it ends) and
``run(context) -> StepResult``.  It imports no ROS itself: the helpers work on the node they are given.
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from puma_uncertainty.progress import Progress


class SuiteError(RuntimeError):
    """The suite cannot run (a node does not start, the results directory cannot be written)."""


@dataclass
class StepResult:
    """What a step returns: numbers for results.json, figure paths relative to the results dir."""

    results: dict[str, Any]
    figures: dict[str, str] = field(default_factory=dict)
    headline: str = ""


@dataclass
class Context:
    """What a step gets: where to write, its options, the ROS client node, earlier results."""

    out_dir: Path
    options: dict[str, Any]
    progress: Progress
    log: Callable[[str], None]
    results: dict[str, dict[str, Any]]
    ros_context: Any = None
    node: Any = None
    executor: Any = None
    node_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    """the parameters each node was started with (its params file + this run's overrides)"""
    wait_recorded: Callable[[Mapping[str, int]], None] = lambda minimums: None
    """waits until the run's recorder has at least so many messages of each topic (a no-op when
    nothing records)"""
    recorded: Callable[[], Mapping[str, int]] = dict
    """the run's recorder's latest per-topic counts ({} when nothing records)"""
    campaigns: Callable[[], Any] = lambda: _no_campaigns()
    """the run's Dask client for in-process trial campaigns (a local cluster of the run's
    ``workers`` processes on 127.0.0.1, started at the first call, closed after the last step)"""

    @property
    def figures_dir(self) -> Path:
        path = self.out_dir / "figures"
        path.mkdir(exist_ok=True)
        return path

    def data_dir(self, step: str) -> Path:
        path = self.out_dir / "data" / step
        path.mkdir(parents=True, exist_ok=True)
        return path

    def relative(self, path: str | os.PathLike[str]) -> str:
        """``path`` relative to the results directory (what results.json stores)."""
        return os.path.relpath(Path(path).absolute(), self.out_dir.absolute())

    @property
    def seed(self) -> int:
        return int(self.options["seed"])


def _no_campaigns() -> Any:
    raise SuiteError("this context has no Dask client for in-process trials")


class Step(Protocol):
    name: str
    nodes: Sequence[str]

    def node_parameters(self, options: Mapping[str, Any]) -> dict[str, dict[str, Any]]: ...

    def run(self, context: Context) -> StepResult: ...


class ClientStep:
    """Base of the steps: the step's name, the nodes it needs, no node parameters of its own."""

    name = ""
    nodes: Sequence[str] = ()

    def node_parameters(self, options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:  # noqa: ARG002
        return {}

    def run(self, context: Context) -> StepResult:
        raise NotImplementedError


class LatestMessage:
    """Keeps the latest message of a topic (a subscription on the suite's node)."""

    def __init__(self, node: Any, msg_type: Any, topic: str, qos: Any) -> None:
        self._node = node
        self._lock = threading.Lock()
        self.message = None
        self.count = 0
        self._subscription = node.create_subscription(msg_type, topic, self._on_message, qos)

    def _on_message(self, msg: Any) -> None:
        with self._lock:
            self.message = msg
            self.count += 1

    def wait_newer(self, count: int, timeout: float) -> Any:
        """The latest message once more than ``count`` have arrived; SuiteError on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                if self.count > count:
                    return self.message
            if time.monotonic() > deadline:
                raise SuiteError(f"no new message on {self._subscription.topic_name} within {timeout:.0f} s")
            time.sleep(0.02)

    def wait_matched(self, timeout: float) -> None:
        """Until the subscription has matched a publisher (its next messages reach it); SuiteError on timeout."""
        deadline = time.monotonic() + timeout
        while self._subscription.get_publisher_count() < 1:
            if time.monotonic() > deadline:
                raise SuiteError(f"no publisher of {self._subscription.topic_name} matched within {timeout:.0f} s")
            time.sleep(0.02)

    def close(self) -> None:
        self._node.destroy_subscription(self._subscription)


UNREAD_RATES = {"joint_state_rate": 50.0, "clock_rate": 10.0}
"""[Hz, sim time] of the run's puma_sim streams that no trial reads (joint states: /tf at 50 Hz in the
bag; /clock); their ticks fall on the readings' (publish_rate 100 Hz), so the readings and their
noise are those of the parameter file's rates (``suite.in_process.world_differences``)."""


def run_sim_overrides(options: Mapping[str, Any]) -> dict[str, Any]:
    """puma_sim's overrides of a run: its seed and pace, the rates of :data:`UNREAD_RATES`."""
    return {"seed": int(options["seed"]), "real_time_factor": float(options.get("real_time_factor", 1.0)),
            **UNREAD_RATES}


@dataclass(frozen=True)
class OwnNode:
    """A node a step starts for itself: ``base`` (the node's executable) in ``namespace``."""

    base: str
    namespace: str
    parameters: dict[str, Any] = field(default_factory=dict)
    ready_services: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return f"{self.namespace}/{self.base}"

