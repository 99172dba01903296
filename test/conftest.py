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


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook, which reads the groups
def pytest_collection_modifyitems(config, items):
    """The tests that start ROS nodes first (the long ones: xdist hands the work out in this order,
    so the short ones fill the end); the tests of a module that share a module-scoped fixture on one
    worker, in the module's order (one fixture for them, and the state it carries from test to test
    the same as in one process)."""
    items.sort(key=lambda item: item.get_closest_marker("ros") is None)
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is not None and any(defs[-1].scope == "module" for defs in info.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
