"""Test session set-up: the loopback DDS profile and ROS domains of each pytest worker's own, before
any rclpy import (ros_helpers.isolate_worker); the shared fixtures of the ROS tests."""
import os

import pytest

import ros_helpers

ros_helpers.isolate_worker()
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def ros_session():
    """A RosSession of the test's own (its client node: ``ros_session.node``), closed at the end."""
    with ros_helpers.RosSession() as session:
        yield session


@pytest.fixture
def node_processes(tmp_path):
    """Start node processes with ``node_processes.start(name, parameters)``; all stopped at the end."""
    with ros_helpers.Processes(tmp_path / "logs") as procs:
        yield procs


@pytest.fixture
def sim_harness():
    """``sim_harness(topics=..., **puma_sim parameters)``: a SimHarness, closed at the end."""
    made: list[ros_helpers.SimHarness] = []

    def make(**kwargs):
        made.append(ros_helpers.SimHarness(**kwargs))
        return made[-1]
    yield make
    for h in made:
        h.close()
