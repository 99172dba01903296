"""Node processes of a suite run: command lines, parameter files, start and clean stop.

A node runs as ``sys.executable -m <module> --ros-args [remaps] --params-file <file> -p ...`` in a
process group of its own (so that a stop reaches its children), with stdout+stderr in a log file.
:func:`namespaced` gives the remappings of a simulator of its own (``sim_<i>``): every relative
name under ``/sim_<i>``, and its absolute ``/clock`` too (N simulators, N clocks);
:func:`namespaced_params_file` copies a node's parameter file section under its namespaced name
(a ``puma_sim:`` section does not match ``/sim_0/puma_sim``).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from puma_uncertainty.paths import read_params_file

def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_param_text(v) for v in value) + "]"
    return str(value)


class NodeProcess:
    """One node (or any module) as a child process in its own process group, logging to a file."""

    def __init__(self, name: str, module: str, log_path: Path, parameters: Mapping[str, Any] | None = None,
                 params_file: Path | None = None, env: Mapping[str, str] | None = None,
                 ros_args: Sequence[str] = ()) -> None:
        self.name = name
        self.ros_args = list(ros_args)
        self.module = module
        self.log_path = log_path
        self.parameters = dict(parameters or {})
        self.params_file = params_file
        self.env = dict(os.environ if env is None else env)
        self.proc: subprocess.Popen | None = None
        self._log = None

    @property
    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", self.module, "--ros-args", *self.ros_args]
        if self.params_file is not None:
            cmd += ["--params-file", str(self.params_file)]
        for key, value in self.parameters.items():
            cmd += ["-p", f"{key}:={_param_text(value)}"]
        return cmd

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = self.log_path.open("ab")
        self._log.write(("$ " + " ".join(self.command) + "\n").encode())
        self._log.flush()
        self.proc = subprocess.Popen(self.command, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=self.env, start_new_session=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_text(self) -> str:
        """The node's output so far (stdout and stderr), '' before it has any."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def log_tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " / ".join([line for line in text if not line.startswith("$ ")][-lines:])

    def stop(self, grace: float = 10.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL to the process group; returns the exit code."""
        if self.proc is None:
            return None
        try:
            for signum, wait in ((signal.SIGINT, grace), (signal.SIGTERM, grace / 2), (signal.SIGKILL, 5.0)):
                if self.proc.poll() is not None:
                    break
                try:
                    os.killpg(self.proc.pid, signum)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(timeout=wait)
                except subprocess.TimeoutExpired:
                    continue
            # leftovers of the group (children of the node) go too
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            return self.proc.wait(timeout=5.0)
        finally:
            if self._log is not None:
                self._log.close()
                self._log = None


def namespaced(namespace: str) -> list[str]:
    """ROS arguments putting a node (and the absolute /clock) under ``/<namespace>``."""
    ns = "/" + namespace.strip("/")
    return ["-r", f"__ns:={ns}", "-r", f"/clock:={ns}/clock"]


def namespaced_params_file(source: Path | None, node: str, namespace: str, target: Path) -> Path | None:
    """``source``'s parameters of ``node`` written to ``target`` under ``/<namespace>/<node>``."""
    params = read_params_file(source, node)
    if not params:
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(yaml.safe_dump({f"/{namespace.strip('/')}/{node}": {"ros__parameters": params}}))
    return target
