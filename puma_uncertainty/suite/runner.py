"""The orchestration of ``puma-uncertainty run`` / ``experiment``: nodes, recorder, steps, results.

A run:
  1. creates the results directory as a hidden sibling ``.<name>.partial-<pid>`` of ``--out``;
  2. starts the nodes the chosen experiments need (``puma_sim``, ``uncertainty_estimator``,
     ``planner``) as processes of their own process group, ``sys.executable -m
     puma_uncertainty.nodes.<name> --ros-args --params-file <share>/config/<name>.yaml -p ...``,
     with stdout+stderr in ``logs/<name>.log``, and waits until their services are visible;
  3. starts the recorder process (all topics into ``bag/``) and waits until it subscribes;
  4. runs each experiment step ``step.run(context) -> StepResult`` in order (a failed step is
     recorded and the following ones still run);
  5. stops the recorder (SIGINT: the bag is finished), then the nodes (SIGINT, then SIGTERM,
     then SIGKILL after grace periods), writes ``results.json`` and the report, and renames
     the directory to ``--out`` when every step succeeded, else to ``<out>.incomplete`` with an
     ``INCOMPLETE`` file saying why.

Results directory layout::

    results.json    every number the report needs (schema below), written last
    report.md, report.html
    figures/        <experiment>_*.png
    bag/            rosbag2 (metadata.yaml + bag.mcap or bag.db3) of every topic
    logs/           <node>.log for each process, suite.log
    data/<step>/    whatever a step keeps besides figures (arrays, trial tables)

``results.json``: ``{"schema", "created_utc", "complete", "error", "wall_time_s", "command",
"options", "software", "environment", "nodes": {name: {"params_file", "parameters", "log",
"exit_code"}}, "bag": {"path", "storage", "message_count", "topics": {t: [type, n]}},
"experiments": {name: {"status", "wall_time_s", "headline", "results", "figures", "error"}}}``
(see :mod:`puma_uncertainty.report.report` for the keys of ``results`` the report shows).

A step is any object with ``name``, ``nodes`` (the nodes it needs), ``node_parameters(options)``
(parameter overrides it needs at node start) and ``run(context)``.  This module imports ROS and
the steps: the CLI imports it only to run; its ``--help`` reads :mod:`puma_uncertainty.suite.options`.
"""
from __future__ import annotations

import contextlib
import json
import os
import platform
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context as RosContext
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from puma_uncertainty.bag.reader import BagReadError, bag_info, message_class
from puma_uncertainty.campaigns.runner import connect
from puma_uncertainty.transport.factory import open_simulator
from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.clients.processes import NodeProcess, namespaced, namespaced_params_file
from puma_uncertainty.report.report import write_report
from puma_uncertainty.ros.dds import apply_dds_profile
from puma_uncertainty.ros.qos import COMMANDS, LATCHED
from puma_uncertainty.ros.spinning import spin_in_thread
from puma_uncertainty.ros.status import status_counts
from puma_uncertainty.suite.results import (choose_domain_id, finish_out_dir, jsonable, prepare_out_dir,
                                            software_versions)
from puma_uncertainty.progress import Progress
from puma_uncertainty.suite.options import STEP_NAMES
from puma_uncertainty.suite.step_api import Context, LatestMessage, OwnNode, Step, SuiteError
from puma_uncertainty.suite.steps.control import ControlStep
from puma_uncertainty.suite.steps.peg_in_hole import PegInHoleStep
from puma_uncertainty.suite.steps.velocity_profile import VelocityProfileStep

RESULTS_SCHEMA = "puma_uncertainty.results/1"
NODES = ("puma_sim", "uncertainty_estimator", "planner")
# What "ready" means for each node: these services exist (relative names under the node).
READY_SERVICES = {
    "puma_sim": ("/puma_sim/reset", "/puma_sim/set_paused"),
    "uncertainty_estimator": ("/uncertainty_estimator/fit", "/uncertainty_estimator/reset"),
    "planner": ("/planner/plan_velocity_profile", "/planner/plan_peg_in_hole"),
}
# Inputs published by the experiment clients: announced by the suite before the steps start,
# so that the recorder subscribes before the first command (type, reliable+volatile QoS).
ANNOUNCED_TOPICS = {
    "/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
}

WORKER_NICENESS = 10
"""added to the local Dask workers' niceness: the ROS steps' processes go first, the trials in process
fill the cores they leave (the numbers do not depend on it: every trial is seeded)"""


# -- the suite -----------------------------------------------------------------------------------
@dataclass
class SuiteConfig:
    out: Path
    steps: Sequence[Step]
    options: dict[str, Any]
    node_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    progress: bool = True
    ready_timeout: float = 120.0
    stop_grace: float = 10.0
    command: Sequence[str] = ()
    drain: float = 1.0  # s between the last step and the recorder's stop: messages in flight land
    extra_nodes: Sequence[str] = ()  # nodes to start even if no step needs them


class Suite:
    """Runs ``config.steps`` against freshly started nodes; see the module docstring."""

    def __init__(self, config: SuiteConfig, echo: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.out = Path(config.out)
        self.work: Path | None = None
        self.echo = echo or (lambda text: print(text, file=sys.stderr, flush=True))
        self.processes: dict[str, NodeProcess] = {}
        self.recorder: NodeProcess | None = None
        self.data: dict[str, Any] = {}
        self._suite_log = None
        self._ros = None
        self._recorder_status: LatestMessage | None = None
        """the recorder's latest per-topic counts (its ~/status)"""

    # logging into logs/suite.log and to the terminal
    def log(self, text: str, echo: bool = False) -> None:
        stamp = datetime.now(timezone.utc).strftime("%H:%M:%S")
        if self._suite_log is not None:
            self._suite_log.write(f"{stamp} {text}\n")
            self._suite_log.flush()
        if echo:
            self.echo(text)

    def own_nodes(self, step: Step) -> list[OwnNode]:
        own = getattr(step, "own_nodes", None)
        return list(own(self.config.options, self.work)) if own is not None else []

    def announced_topics(self) -> dict[str, str]:
        """The command topics of every simulator the steps use (root and namespaced)."""
        topics = dict(ANNOUNCED_TOPICS)  # always: waiting for them is waiting for the recorder to be up
        for step in self.config.steps:
            for own in self.own_nodes(step):
                if own.base == "puma_sim":
                    topics.update({f"/{own.namespace}{t}": ty for t, ty in ANNOUNCED_TOPICS.items()})
        return topics

    def required_nodes(self) -> list[str]:
        wanted = set(self.config.extra_nodes)
        for step in self.config.steps:
            wanted.update(step.nodes)
        return [n for n in NODES if n in wanted] + sorted(wanted - set(NODES))

    def run(self) -> tuple[Path, dict[str, Any]]:
        """Run everything; returns (final results directory, results.json content)."""
        sims = self.config.options.get("sims", 1)
        if not isinstance(sims, int) or isinstance(sims, bool) or sims < 1:
            raise SuiteError(f"sims={sims!r}: the number of simulators must be an integer >= 1")
        self.work = prepare_out_dir(self.out)
        self._suite_log = (self.work / "logs" / "suite.log").open("a")
        start = time.monotonic()
        env = os.environ.copy()
        dds_mode = apply_dds_profile(env)
        env["ROS_DOMAIN_ID"] = str(choose_domain_id(env))
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID",)})
        apply_dds_profile()
        self.data = self._new_data(env, dds_mode)
        error: str | None = None
        previous_term = signal.getsignal(signal.SIGTERM)
        restored_int = None
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
            if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
                # started in the background of a shell (SIGINT ignored, and inherited by every node):
                # a SIGINT must still stop the run, and the suite's SIGINT must still stop the nodes
                restored_int = signal.SIG_IGN
                signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            self.log(f"results in {self.out} (working in {self.work}), ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}")
            self._start_ros()
            record = self.config.options.get("record", True)
            # everything starts at once (imports and pybullet take seconds), then each is waited for
            if record:
                self._launch_recorder(env)
            self._start_nodes(env)
            if record:
                self._wait_recorder()
            self._run_steps()
        except KeyboardInterrupt:
            error = "interrupted (SIGINT/SIGTERM)"
            self.log(error, echo=True)
        except SuiteError as failure:
            error = str(failure)
            self.log(f"error: {error}")
        except Exception as failure:  # keep the logs and say where: never a silent half result
            error = f"{type(failure).__name__}: {failure}"
            self.log(traceback.format_exc())
        finally:
            # a second Ctrl-C must not cut the clean-up short (children would be left running)
            main = threading.current_thread() is threading.main_thread()
            previous_int = signal.getsignal(signal.SIGINT)
            if main:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
            try:
                self._stop_all()
            finally:
                self._stop_ros()
                if main:
                    signal.signal(signal.SIGINT, previous_int if restored_int is None else restored_int)
                    signal.signal(signal.SIGTERM, previous_term)
        return self._finish(error, start)

    def _new_data(self, env: Mapping[str, str], dds_mode: str) -> dict[str, Any]:
        """results.json before the run: what runs, where, with which software."""
        return {
            "schema": RESULTS_SCHEMA,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "complete": False, "error": None, "wall_time_s": None,
            "command": list(self.config.command), "options": dict(self.config.options),
            "software": software_versions(),
            "environment": {"ROS_DOMAIN_ID": env["ROS_DOMAIN_ID"], "PUMA_UNCERTAINTY_DDS": dds_mode,
                            "host": platform.node()},
            "nodes": {}, "bag": None,
            "experiments": {s.name: {"status": "pending"} for s in self.config.steps},
        }

    def _finish(self, error: str | None, start: float) -> tuple[Path, dict[str, Any]]:
        """After the nodes stopped: the offline check, every step's status, results.json and the
        report, the directory renamed to ``--out`` (or ``.incomplete``)."""
        self._offline_check()
        for entry in self.data["experiments"].values():
            if entry.get("status") == "pending":
                entry["status"] = "not run"
        failed = [n for n, e in self.data["experiments"].items() if e.get("status") != "ok"]
        if error is None and failed:
            error = "experiment(s) not successful: " + ", ".join(failed)
        self.data["error"] = error
        self.data["complete"] = error is None
        self.data["wall_time_s"] = round(time.monotonic() - start, 3)
        self._write_results()
        self._suite_log.close()
        self._suite_log = None
        final = finish_out_dir(self.work, self.out, error is None, error or "")
        return final, self.data

    # -- ROS client side -----------------------------------------------------------------------
    def _start_ros(self) -> None:
        context = RosContext()
        # no rclpy signal handlers: Ctrl-C is a KeyboardInterrupt here, and the suite cleans up
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("puma_uncertainty_suite", context=context)
        # one thread: a thread-pool task per message of the clients' fast streams (clock, wrenches)
        # cost more CPU than the callbacks themselves
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        thread = spin_in_thread(executor, "suite-executor")
        self._ros = (context, node, executor, thread)

    def _stop_ros(self) -> None:
        if self._ros is None:
            return
        context, node, executor, thread = self._ros
        self._ros = None
        try:
            # the spin loop ends before the node goes: a callback taken after its destruction was
            # requested fails (rclpy prints "exception was never retrieved" for each)
            executor.shutdown(timeout_sec=5.0)
            thread.join(timeout=5.0)
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
            thread.join(timeout=5.0)

    def _wait(self, condition: Callable[[], bool], what: str, process: NodeProcess | None = None) -> None:
        deadline = time.monotonic() + self.config.ready_timeout
        while not condition():
            if process is not None and not process.alive():
                raise SuiteError(f"{process.name} exited ({process.proc.returncode}) while starting: "
                                 f"{process.log_tail()} (log: logs/{process.log_path.name})")
            if time.monotonic() > deadline:
                raise SuiteError(f"gave up after {self.config.ready_timeout:.0f} s waiting for {what}")
            time.sleep(0.1)

    # -- processes -----------------------------------------------------------------------------
    def _node_parameters(self, name: str) -> dict[str, Any]:
        merged: dict[str, Any] = {}
        for step in self.config.steps:
            merged.update(step.node_parameters(self.config.options).get(name, {}))
        merged.update(self.config.node_parameters.get(name, {}))
        return merged

    def _start_nodes(self, env: dict[str, str]) -> None:
        _, node, _, _ = self._ros
        ready: dict[str, tuple[str, ...]] = {}
        for name in self.required_nodes():
            params_file = node_params_file(name)
            overrides = self._node_parameters(name)
            if name == "puma_sim":
                # paused until a step's client runs it (_pace): as fast as possible it would take
                # a core from the steps that run before (the control experiment's own simulators)
                overrides.setdefault("start_paused", True)
            self._start_process(name, name, f"puma_uncertainty.nodes.{name}", params_file, overrides, env)
            ready[name] = READY_SERVICES.get(name, ())
        # the steps' own nodes (namespaced simulators and estimators): the user's -p NODE:... apply too
        for step in self.config.steps:
            for own in self.own_nodes(step):
                params_file = namespaced_params_file(node_params_file(own.base), own.base, own.namespace,
                                                     self.work / "logs" / f"{own.namespace}.{own.base}.yaml")
                overrides = {**own.parameters, **self.config.node_parameters.get(own.base, {})}
                self._start_process(own.name, own.base, f"puma_uncertainty.nodes.{own.base}", params_file,
                                    overrides, env, namespaced(own.namespace))
                ready[own.name] = own.ready_services
        for name, process in self.processes.items():
            services = ready.get(name, ())

            def is_ready(services=services) -> bool:
                have = {n for n, _ in node.get_service_names_and_types()}
                return all(s in have for s in services)

            self._wait(is_ready, f"{name}'s services {', '.join(services)}", process)
            self.log(f"{name} ready")

    def _start_process(self, name: str, base: str, module: str, params_file: Path | None,
                       overrides: dict[str, Any], env: dict[str, str], ros_args: Sequence[str] = ()) -> None:
        log = self.work / "logs" / f"{name.replace('/', '.')}.log"
        process = NodeProcess(name, module, log, overrides, params_file, env, ros_args)
        self.processes[name] = process
        self.data["nodes"][name] = {
            "params_file": str(params_file) if params_file else None,
            "parameters": {**read_params_file(params_file, base), **overrides},
            "log": os.path.relpath(log, self.work), "exit_code": None,
        }
        if params_file is not None and ros_args:  # a namespaced copy: its section is /<ns>/<node>
            section = next(iter((yaml.safe_load(params_file.read_text()) or {}).values()), {})
            self.data["nodes"][name]["parameters"] = {**(section.get("ros__parameters") or {}), **overrides}
        self.log(f"starting {name}: {' '.join(process.command)}")
        process.start()

    def _stop_process(self, name: str) -> None:
        process = self.processes.pop(name, None)
        if process is None:
            return
        code = process.stop(self.config.stop_grace)
        self.data["nodes"][name]["exit_code"] = code
        self.log(f"{name} stopped ({code})")

    def _launch_recorder(self, env: dict[str, str]) -> None:
        _, node, _, _ = self._ros
        storage = self.config.options.get("storage", "mcap")
        self._announcers = [node.create_publisher(message_class(t), topic, COMMANDS)
                            for topic, t in self.announced_topics().items()]
        self._recorder_status = LatestMessage(node, DiagnosticArray, "/recorder/status", LATCHED)
        self.recorder = NodeProcess(
            "recorder", "puma_uncertainty.nodes.recorder", self.work / "logs" / "recorder.log",
            {"output": str(self.work / "bag"), "storage": storage, "discovery_period": 0.5}, None, env)
        self.data["nodes"]["recorder"] = {"params_file": None,
                                          "parameters": {**self.recorder.parameters, "output": "bag"},
                                          "log": "logs/recorder.log", "exit_code": None}
        self.recorder.start()

    def _wait_recorder(self) -> None:
        _, node, _, _ = self._ros
        watched = list(self.announced_topics())

        def subscribed() -> bool:
            return all(any(i.node_name == "recorder" for i in node.get_subscriptions_info_by_topic(t))
                       for t in watched)

        self._wait(subscribed, "the recorder's subscriptions", self.recorder)
        # Its subscriptions exist while the recorder is still being constructed (it subscribes to what it
        # finds at once); a SIGINT then stops it before it has a node to close, and the bag is left
        # without metadata.yaml.  Its last start-up line ("recording ... to <bag> (<storage>)") says
        # the node is built: from then on a signal finishes the bag.
        self._wait(self._recorder_constructed, "the recorder's start-up", self.recorder)
        self.log("recorder ready")

    def _recorded(self) -> dict[str, int]:
        """The recorder's latest per-topic counts (its ~/status); {} when nothing records."""
        if self.recorder is None or self._recorder_status is None:
            return {}
        return status_counts(self._recorder_status.message)

    def _wait_recorded(self, minimums: Mapping[str, int]) -> None:
        """Until the recorder has recorded at least ``minimums[topic]`` messages of each topic
        (nothing when not recording): a publisher's first samples reach only the readers it has
        matched already (the recorder subscribes to a new topic some time after it appears), and
        a recorder that falls too far behind loses samples."""
        if self.recorder is None or self._recorder_status is None:
            return
        self._wait(lambda: all(self._recorded().get(t, 0) >= n for t, n in minimums.items()),
                   "the recorder: " + ", ".join(f"{t} >= {n}" for t, n in minimums.items()), self.recorder)

    def _recorder_constructed(self) -> bool:
        try:
            text = self.recorder.log_path.read_text(errors="replace")
        except OSError:
            return False
        return re.search(r"\[recorder\]: recording .* to .* \((mcap|sqlite3)\)", text) is not None

    def _stop_all(self) -> None:
        if self.recorder is not None:
            if self.recorder.alive():
                time.sleep(self.config.drain)
            code = self.recorder.stop(self.config.stop_grace)
            self.data["nodes"]["recorder"]["exit_code"] = code
            self.log(f"recorder stopped ({code})")
            self._describe_bag()
            self.recorder = None
        for name in reversed(list(self.processes)):
            self._stop_process(name)

    def _describe_bag(self) -> None:
        bag = self.work / "bag"
        try:
            info = bag_info(bag)
        except (BagReadError, FileNotFoundError) as error:
            self.data["bag"] = {"path": "bag", "storage": self.config.options.get("storage"),
                                "error": str(error)}
            return
        self.data["bag"] = {"path": "bag", "storage": self.config.options.get("storage", "mcap"),
                            "message_count": info["message_count"],
                            "duration_s": info["duration_ns"] * 1e-9,
                            "topics": {t: [ty, n] for t, (ty, n) in info["topics"].items()}}

    # -- steps ---------------------------------------------------------------------------------
    def _run_steps(self) -> None:
        with contextlib.ExitStack() as stack:
            clients: list[Any] = []

            def campaigns() -> Any:
                if not clients:
                    scheduler = self.config.options.get("scheduler")
                    self.log(f"Dask scheduler {scheduler}" if scheduler else
                             f"starting {self.config.options['workers']} Dask worker(s) on 127.0.0.1")
                    # the workers start beside the nodes: as long as a node may take to come up
                    client = stack.enter_context(connect(scheduler, int(self.config.options["workers"]),
                                                         connect_timeout=self.config.ready_timeout))
                    if not scheduler:   # the ROS steps first: the trials in process take what they leave
                        client.run(os.nice, WORKER_NICENESS)
                    clients.append(client)
                return clients[0]

            if any(int(self.config.options.get(getattr(step, "in_process_option", ""), 0) or 0) > 0
                   for step in self.config.steps):
                campaigns()   # here: a Dask client is closed in the thread that opened it
            self._run_steps_with(campaigns)

    def _run_steps_with(self, campaigns: Callable[[], Any]) -> None:
        context, node, executor, _ = self._ros
        done: dict[str, dict[str, Any]] = {}
        contexts = {}
        for position, step in enumerate(self.config.steps):
            progress = Progress(step.name, self.config.progress, position=position)
            contexts[step.name] = Context(
                out_dir=self.work, options=dict(self.config.options), progress=progress,
                log=lambda text, n=step.name: self.log(f"[{n}] {text}"), results=done,
                ros_context=context, node=node, executor=executor, wait_recorded=self._wait_recorded,
                recorded=self._recorded, campaigns=campaigns,
                node_parameters={n: dict(i.get("parameters") or {}) for n, i in self.data["nodes"].items()})
        for step in self.config.steps:   # what a step can start before its turn (trials in process)
            start = getattr(step, "start", None)
            if start is not None:
                start(contexts[step.name])
        for step in self.config.steps:
            entry = self.data["experiments"][step.name]
            ctx = contexts[step.name]
            progress = ctx.progress
            self._pace(step, node)
            self.log(f"step {step.name} starts", echo=not progress.bar)
            started = time.monotonic()
            entry["wall_window_ns"] = [time.time_ns(), None]
            try:
                result = step.run(ctx)
                entry.update(status="ok", results=jsonable(result.results), figures=dict(result.figures),
                             headline=result.headline)
                done[step.name] = entry["results"]
            except KeyboardInterrupt:
                entry.update(status="interrupted")
                raise
            except Exception as failure:
                entry.update(status="failed", error=f"{type(failure).__name__}: {failure}")
                self.log(f"step {step.name} failed:\n{traceback.format_exc()}")
                self.echo(f"{step.name}: failed: {type(failure).__name__}: {failure}")
            finally:
                entry["wall_time_s"] = round(time.monotonic() - started, 3)
                entry["wall_window_ns"][1] = time.time_ns()
                progress.close()
                for own in self.own_nodes(step):  # a step's own simulators must not run on idle
                    self._stop_process(own.name)
                if "puma_sim" in step.nodes:
                    self._pause_root(node)

    def _pace(self, step: Step, node: Any) -> None:
        """puma_sim's real_time_factor for ``step``: the run's (0 = as fast as possible).  The
        root puma_sim stays paused: a step's clients run it for their trials (idle at
        real_time_factor 0 it would take a core and fill the bag with nothing)."""
        if "puma_sim" not in self.processes or "puma_sim" not in step.nodes:
            return
        wanted = float(self.config.options.get("real_time_factor", 0.0))
        current = self.data["nodes"]["puma_sim"]["parameters"].get("real_time_factor")
        if current is not None and float(current) == wanted:
            return
        # paused while the pace changes: puma_sim re-anchors its clock on (un)pause, and a new
        # factor read against the old anchor can make its simulation thread sleep for minutes
        sim = open_simulator(node=node, streams=(), timeout=30.0)
        try:
            sim.set_paused(True)
            sim.set_parameters({"real_time_factor": wanted})
        except RuntimeError as error:
            raise SuiteError(str(error)) from None
        finally:
            sim.close()
        self.data["nodes"]["puma_sim"]["parameters"]["real_time_factor"] = wanted
        self.data["experiments"][step.name]["real_time_factor"] = wanted
        self.log(f"puma_sim real_time_factor = {wanted:g} for {step.name}")

    def _pause_root(self, node: Any) -> None:
        """The root puma_sim paused after a step (its clients may leave it running)."""
        if "puma_sim" not in self.processes or not self.processes["puma_sim"].alive():
            return
        sim = open_simulator(node=node, streams=(), timeout=30.0)
        try:
            sim.set_paused(True)
        except RuntimeError as error:   # the next step says what went wrong with it
            self.log(f"puma_sim not paused after a step: {error}")
        finally:
            sim.close()

    def _offline_check(self) -> None:
        """The control step's estimate again from the bag: the bag holds what the estimators saw."""
        entry = self.data["experiments"].get("control")
        bag = self.data.get("bag") or {}
        step = next((s for s in self.config.steps if s.name == "control"), None)
        if not entry or entry.get("status") != "ok" or not bag.get("topics") or not hasattr(step, "offline_check"):
            return
        try:
            step.offline_check(self.work, entry, self.data["nodes"], self.log)
        except Exception as failure:  # a cross-check: its failure is reported, not fatal
            entry["results"].setdefault("details", {})["offline from bag"] = f"failed: {failure}"
            self.log(f"offline estimate from the bag failed: {failure}")

    def _write_results(self) -> None:
        path = self.work / "results.json"
        tmp = path.with_name(".results.json.tmp")
        tmp.write_text(json.dumps(jsonable(self.data), indent=2, sort_keys=False) + "\n")
        tmp.replace(path)
        try:
            write_report(self.work, self.data)
        except Exception as failure:  # the numbers are saved; a report can be rebuilt later
            self.log(f"report failed: {failure}")


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:  # noqa: ARG001
    raise KeyboardInterrupt


STEP_FACTORIES: dict[str, Callable[[], Step]] = dict(zip(STEP_NAMES, (ControlStep, VelocityProfileStep,
                                                                       PegInHoleStep), strict=True))
"""Each step's class, under its name (:data:`~puma_uncertainty.suite.options.STEP_NAMES`, in that order)."""


def resolve_steps(names: Iterable[str]) -> list[Step]:
    """The steps called ``names`` (``control``, ``velocity-profile``, ``peg-in-hole``), in that order."""
    steps = []
    for name in names:
        factory = STEP_FACTORIES.get(name)
        if factory is None:
            raise ValueError(f"experiment {name!r}: expected one of {', '.join(STEP_NAMES)}")
        steps.append(factory())
    return steps
