"""The one ``main()`` of every node: DDS profile, init, spin, clean shutdown."""
from __future__ import annotations

import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from puma_uncertainty.ros.dds import apply_dds_profile


def run_node(factory: Callable[[], rclpy.node.Node], args: Sequence[str] | None = None) -> int:
    """Create the node from ``factory`` and spin it until Ctrl-C, SIGTERM or an external shutdown.

    Returns the process exit code: 0 on a clean stop, 1 when the node failed to start
    (for instance an invalid parameter file), with the reason on stderr and no traceback.
    """
    apply_dds_profile()
    interrupted = []

    def on_sigint(signum, frame):
        # no KeyboardInterrupt: it would leave the callback at work half done (a URDF read and
        # not parsed); rclpy's handler, chained before this one, wakes the executor to see the flag
        interrupted.append(signum)

    # installed before rclpy.init so that rclpy's handler chains to it
    signal.signal(signal.SIGINT, on_sigint)
    rclpy.init(args=list(sys.argv if args is None else args))
    node = None
    try:
        try:
            node = factory()
        except (ValueError, FileNotFoundError, KeyError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not interrupted and rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # Ctrl-C landing while rclpy converts a taken message surfaces as pybind11's RuntimeError
        # ("Unable to convert call argument") instead of KeyboardInterrupt; a callback that was at
        # work when SIGTERM shut the context down fails on it (RCLError "context is invalid"): stops.
        if not interrupted and rclpy.ok():
            raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0
