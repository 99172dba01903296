"""Campaigns on Dask: the same numbers on 1 and 2 local workers and on a cluster started from its
real parts (``dask scheduler`` and ``dask worker`` processes of the venv, on 127.0.0.1); a killed
worker's task runs again with the numbers unchanged; the command writes its JSON, table and figure;
every server listens on loopback only."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import psutil
import pytest
import yaml
from ros_helpers import wait_until

from puma_uncertainty import cli
from puma_uncertainty.campaigns.runner import connect, run_campaign
from puma_uncertainty.campaigns.spec import parse_spec, trial_seeds

pytestmark = pytest.mark.slow

SMALL = {"experiment": "velocity_profile", "seed": 11, "trials": 30, "chunk": 7,
         "settings": {"sigma_m": 1e-3, "tau_max": 5.0}, "grid": {"f_max": [8.0, 12.0], "planner": ["optimised", "constant"]}}
# slower trials (~0.2 s each), so that a worker can be killed while it runs one
SLOW = {"experiment": "estimator_coverage", "seed": 5, "trials": 12, "chunk": 2, "grid": {"sigma_m": [1.4e-3]}}
DASK = Path(sys.executable).parent / "dask"
# without a dashboard their HTTP routes still listen, on every interface unless told otherwise
LOOPBACK_HTTP = ("--no-dashboard", "--dashboard-address", "127.0.0.1:0")
START_TIMEOUT = 60.0   # [s] for a scheduler or worker process to come up


def reference(spec):
    """The campaign's outcomes computed in this process, without Dask."""
    out = []
    for cell in spec.cells:
        prepared = spec.adapter.prepare(cell)
        trials = spec.adapter.trials(cell, prepared, trial_seeds(spec.seed, 0, spec.trials))
        out.append((prepared.predicted, {e: np.array([t[e] for t in trials]) for e in prepared.predicted}))
    return out


def assert_reference(result, expected):
    assert len(result.cells) == len(expected)
    for cell, (predicted, outcomes) in zip(result.cells, expected):
        assert cell.prepared.predicted == predicted
        assert cell.outcomes.keys() == outcomes.keys()
        for event in outcomes:
            np.testing.assert_array_equal(cell.outcomes[event], outcomes[event])


def listening(pids):
    """The TCP listening addresses of these processes and their children."""
    addresses = []
    for pid in pids:
        try:
            procs = [psutil.Process(pid)]
            procs += procs[0].children(recursive=True)
        except psutil.NoSuchProcess:
            continue
        for p in procs:
            try:
                addresses += [c.laddr for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN]
            except psutil.NoSuchProcess:
                pass
    return addresses


def test_one_and_two_local_workers_give_the_in_process_numbers():
    spec = parse_spec(SMALL)
    expected = reference(spec)
    seen = []

    def note(done, total):  # while the cluster is up: every server of it on loopback only
        if not seen:
            seen.extend(listening([os.getpid()]))

    one = run_campaign(spec, workers=1, progress=False)
    with connect(workers=2) as client:
        two = run_campaign(spec, client, progress=False, on_chunk=note)
        # other chunks, same numbers: each trial draws from its own seed only
        rechunked = run_campaign(parse_spec({**SMALL, "chunk": 30}), client, progress=False)
    assert one.workers == 1 and two.workers == 2
    assert_reference(one, expected)
    assert_reference(two, expected)
    assert one.same_numbers(two) and rechunked.same_numbers(one)
    assert seen and all(a.ip == "127.0.0.1" for a in seen), seen


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes of the venv on 127.0.0.1, stopped on close."""

    def __init__(self, tmp_path: Path, workers: int) -> None:
        self.procs: list[subprocess.Popen] = []
        self.logs = tmp_path
        file = tmp_path / "scheduler.json"
        self.scheduler = self._start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                     *LOOPBACK_HTTP, "--scheduler-file", str(file))
        wait_until(lambda: self.scheduler.poll() is not None or (file.exists() and file.stat().st_size > 0),
                   START_TIMEOUT, "the scheduler's file")
        assert self.scheduler.poll() is None, (tmp_path / "scheduler.log").read_text()
        self.address = json.loads(file.read_text())["address"]
        self.workers = [self._start(f"worker{i}", "worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                    "--no-nanny", *LOOPBACK_HTTP, "--name", f"w{i}") for i in range(workers)]

    def _start(self, log: str, *args: str) -> subprocess.Popen:
        with open(self.logs / f"{log}.log", "w") as out:
            proc = subprocess.Popen([str(DASK), *args], stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        """The workers first (a scheduler that goes first leaves them retrying), then the scheduler."""
        for group in (self.workers, [self.scheduler]):
            for proc in group:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            for proc in group:
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10)


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path, workers=2)
    try:
        yield c
    finally:
        c.close()


def test_a_cluster_from_its_real_parts_gives_the_same_numbers(cluster, tmp_path):
    spec = parse_spec(SMALL)
    with connect(cluster.address, connect_timeout=START_TIMEOUT) as client:
        client.wait_for_workers(2, timeout=START_TIMEOUT)
        result = run_campaign(spec, client, progress=False)
        assert result.workers == 2
    assert_reference(result, reference(spec))
    assert all(a.ip == "127.0.0.1" for a in listening([p.pid for p in cluster.procs]))
    # and through the command, reached with --scheduler
    spec_file = tmp_path / "small.yaml"
    spec_file.write_text(yaml.safe_dump(SMALL))
    out = tmp_path / "out"
    assert cli.main(["campaign", str(spec_file), "--scheduler", cluster.address, "--out", str(out),
                     "--no-progress"]) == 0
    data = json.loads((out / "campaign.json").read_text())
    for cell, mine in zip(data["cells"], result.cells):
        assert cell["outcomes"]["success"] == "".join("1" if h else "0" for h in mine.outcomes["success"])


def test_a_killed_workers_task_runs_again_with_the_same_numbers(cluster):
    spec = parse_spec(SLOW)
    killed = []
    with connect(cluster.address, connect_timeout=START_TIMEOUT) as client:
        client.wait_for_workers(2, timeout=START_TIMEOUT)
        names = {addr: w["name"] for addr, w in client.scheduler_info()["workers"].items()}

        def kill_one(done, total):
            if killed:
                return
            busy = [addr for addr, keys in client.processing().items() if keys]
            if busy:  # a worker in the middle of a task: kill it for good (no nanny)
                running = len(client.processing()[busy[0]])
                index = int(str(names[busy[0]])[1:])
                cluster.workers[index].kill()
                cluster.workers[index].wait(timeout=20)
                killed.append((busy[0], running))

        result = run_campaign(spec, client, progress=False, on_chunk=kill_one)
        assert len(client.scheduler_info()["workers"]) == 1
    assert killed and killed[0][1] >= 1, killed
    assert_reference(result, reference(spec))


def test_the_command_writes_json_table_and_figure(tmp_path, capsys):
    spec_file = tmp_path / "small.yaml"
    spec_file.write_text(yaml.safe_dump(SMALL))
    out = tmp_path / "out"
    assert cli.main(["campaign", str(spec_file), "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr()[0]
    data = json.loads((out / "campaign.json").read_text())
    assert len(data["rows"]) == 4 and data["run"]["trials"] == 4 * SMALL["trials"]
    for row, cell in zip(data["rows"], data["cells"]):
        hits = cell["outcomes"]["success"]
        assert len(hits) == SMALL["trials"] and row["successes"] == hits.count("1")
        assert row["measured"] == pytest.approx(row["successes"] / row["trials"])
        assert row["agrees_3_sigma"] == (row["binomial_p_value"] >= 0.0027)
    table = (out / "table.md").read_text()
    assert table.count("\n| ") == 4 and "within 3 standard errors" in table and table in printed
    png = (out / "calibration.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
