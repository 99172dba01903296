"""ros.node_main.run_node: a Ctrl-C that lands while rclpy converts a taken message is a clean stop.

pybind11 turns the KeyboardInterrupt raised inside the conversion into a RuntimeError ("Unable to
convert call argument '0' to Python object"); puma_sim exited 1 on it in CI.  Here a timer callback
plays that conversion: it sends itself SIGINT and turns the KeyboardInterrupt into that RuntimeError.
"""
import subprocess
import sys

import pytest

PROBE = """
import os, signal, sys
from puma_uncertainty.ros.node_main import run_node

def factory():
    from rclpy.node import Node
    node = Node("node_main_probe")

    def tick():
        try:
            if {signal}:
                os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10**7):   # the Python handler runs between two bytecodes
                pass
        except KeyboardInterrupt:
            pass
        raise RuntimeError("Unable to convert call argument '0' to Python object")
    node.create_timer(0.01, tick)
    return node

sys.exit(run_node(factory, []))
"""


@pytest.mark.parametrize("signal, code", [(True, 0), (False, 1)], ids=["after-sigint", "without-sigint"])
def test_runtime_error_is_a_stop_only_after_sigint(signal, code):
    done = subprocess.run([sys.executable, "-c", PROBE.format(signal=signal)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == code, done.stderr[-2000:]
    if not signal:
        assert "Unable to convert call argument" in done.stderr
