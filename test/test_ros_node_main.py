"""ros.node_main.run_node: a signal that lands while a callback is at work is a clean stop.

* SIGINT while rclpy converts a taken message: pybind11 turns the KeyboardInterrupt raised inside
  the conversion into a RuntimeError ("Unable to convert call argument '0' to Python object");
  puma_sim exited 1 on it in CI.
* SIGTERM while the planner plans: rclpy shuts the context down and the callback's next publish
  raises RCLError ("publisher's context is invalid"); the planner exited 1 on it.

A timer callback plays both; without a signal its RuntimeError is a failure (exit 1).  And Ctrl-C
does not cut a callback short: the recorder counted a URDF and, interrupted while it parsed it,
never made its transforms; the callback at work finishes, then the node stops.
"""
import subprocess
import sys

import pytest

PROBE = """
import os, signal, sys, time
import rclpy
from std_msgs.msg import String
from puma_uncertainty.ros.node_main import run_node

SIGNAL = {signal!r}

def factory():
    from rclpy.node import Node
    node = Node("node_main_probe")
    pub = node.create_publisher(String, "node_main_probe", 1)

    def tick():
        if SIGNAL == "SIGTERM":
            os.kill(os.getpid(), signal.SIGTERM)
            deadline = time.monotonic() + 20.0
            while rclpy.ok() and time.monotonic() < deadline:
                time.sleep(0.01)   # polls, bounded: rclpy's handler shuts the context down on its thread
            pub.publish(String())      # RCLError: the context is gone
        try:
            if SIGNAL == "SIGINT":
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


@pytest.mark.parametrize("signal, code", [("SIGINT", 0), ("SIGTERM", 0), (None, 1)])
def test_a_callback_failing_on_a_signal_is_a_stop_and_without_one_a_failure(signal, code):
    done = subprocess.run([sys.executable, "-c", PROBE.format(signal=signal)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == code, done.stderr[-2000:]
    if signal is None:
        assert "Unable to convert call argument" in done.stderr


FINISHING = """
import os, signal, sys
from puma_uncertainty.ros.node_main import run_node

def factory():
    from rclpy.node import Node
    node = Node("node_main_finishing")
    ticks = []

    def tick():
        ticks.append(1)
        if len(ticks) == 1:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10**7):   # a callback at work when the signal lands
                pass
            print("finished", flush=True)
    node.create_timer(0.01, tick)
    return node

sys.exit(run_node(factory, []))
"""


def test_ctrl_c_lets_the_callback_at_work_finish_then_stops():
    done = subprocess.run([sys.executable, "-c", FINISHING], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["finished"], (done.stdout, done.stderr[-2000:])
