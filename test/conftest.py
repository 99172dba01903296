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


# each test file's seconds in the last run (pytest's cache): the order the next run hands them out in
FILE_SECONDS = "puma_uncertainty/file_seconds"
_seconds: dict[str, float] = {}


def pytest_collection_modifyitems(config, items):
    """The test files in the order xdist hands them out (``--dist loadfile``: a file to one worker,
    its module fixtures once and its tests in order, as in one process): the longest first by the
    last run's times, else (a fresh clone) the files with ROS tests first, the long ones; the
    short ones fill the end."""
    cache = getattr(config, "cache", None)
    seconds = cache.get(FILE_SECONDS, {}) if cache is not None else {}
    ros = {item.nodeid.split("::")[0] for item in items if item.get_closest_marker("ros")}

    def key(item):
        path = item.nodeid.split("::")[0]
        return -seconds.get(path, 0.0), path not in ros
    items.sort(key=key)  # stable: each file's tests keep their order


def pytest_runtest_logreport(report):
    path = report.nodeid.split("::")[0]
    _seconds[path] = _seconds.get(path, 0.0) + report.duration


def pytest_sessionfinish(session):
    cache = getattr(session.config, "cache", None)
    if cache is not None and _seconds and not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller: every report
        cache.set(FILE_SECONDS, {**cache.get(FILE_SECONDS, {}), **_seconds})
