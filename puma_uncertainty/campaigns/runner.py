"""Run a campaign on Dask distributed: a local cluster on 127.0.0.1 or any scheduler.

Tasks: one ``prepare`` per cell (its plan and prediction), then per cell one task per chunk of
trials (:meth:`CampaignSpec.chunks`) that depends on it.  Each trial draws only from its own seed
(:func:`.spec.trial_seeds`), and the results are put in place by trial index, so any number of
workers, any order and any re-run give the same numbers.  A worker that dies loses its running
tasks (and the plans it held); the scheduler runs them again elsewhere (up to its
``allowed-failures``), with the same seeds.

Every wait is bounded: connecting (``connect_timeout``), and each wait for the next finished task
(``stall_timeout``: a campaign in which no task finishes for that long is stopped).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Prepared
from puma_uncertainty.campaigns.registry import EXPERIMENTS
from puma_uncertainty.campaigns.spec import CampaignSpec, SpecError, trial_seeds
from puma_uncertainty.progress import Progress

__all__ = ["CampaignError", "CampaignResult", "CellResult", "connect", "run_campaign"]

CONNECT_TIMEOUT = 20.0   # [s]
STALL_TIMEOUT = 600.0    # [s] without any task finishing


class CampaignError(RuntimeError):
    """The campaign started but could not finish (a task failed, or nothing finished in time)."""


@dataclass
class CellResult:
    """One cell: its settings, prediction and per-trial outcomes (event -> bool array by trial index)."""

    settings: dict[str, Any]
    prepared: Prepared
    outcomes: dict[str, np.ndarray]

    def same_numbers(self, other: CellResult) -> bool:
        return (self.settings == other.settings and self.prepared.predicted == other.prepared.predicted
                and self.outcomes.keys() == other.outcomes.keys()
                and all(np.array_equal(self.outcomes[k], other.outcomes[k]) for k in self.outcomes))


@dataclass
class CampaignResult:
    spec: CampaignSpec
    cells: list[CellResult]
    workers: int
    scheduler: str
    elapsed: float
    """wall time of the trials and plans [s] (connecting excluded)"""
    tasks: int = 0

    def same_numbers(self, other: CampaignResult) -> bool:
        """Same settings, predictions and outcomes, trial by trial (how it ran aside)."""
        return len(self.cells) == len(other.cells) and all(a.same_numbers(b) for a, b in zip(self.cells, other.cells))

    @property
    def trials_per_second(self) -> float:
        return self.spec.total_trials / self.elapsed if self.elapsed > 0 else math.inf


# -- what runs on the workers (module-level: workers import it) --------------------------------------
def _prepare(experiment: str, cell: dict[str, Any]) -> Prepared:
    return EXPERIMENTS[experiment].prepare(cell)


def _run_chunk(experiment: str, cell: dict[str, Any], prepared: Prepared, seed: int, start: int,
               stop: int) -> tuple[int, list[dict[str, bool]]]:
    outcomes = EXPERIMENTS[experiment].trials(cell, prepared, trial_seeds(seed, start, stop))
    if len(outcomes) != stop - start:
        raise RuntimeError(f"{experiment}: {len(outcomes)} outcomes for {stop - start} trials")
    return start, outcomes


# -- the client side -----------------------------------------------------------------------------------
@contextmanager
def connect(scheduler: str | None = None, workers: int = 1, connect_timeout: float = CONNECT_TIMEOUT
            ) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` (``tcp://HOST:PORT``), else to a new local cluster of
    ``workers`` single-threaded worker processes on 127.0.0.1, closed on exit.  Its scheduler's HTTP
    routes (a dashboard only where bokeh is installed) listen on a free loopback port: by default
    (``:8787``) on every interface, and with no address on port 8787, shared with any other
    cluster of the machine.  An unreachable scheduler is a
    :class:`SpecError` (nothing has run); workers that cannot reach theirs stop after
    ``connect_timeout``."""
    from distributed import Client, LocalCluster  # dask (~1 s of start-up): only a campaign's run needs it

    if scheduler is not None:
        if not scheduler.startswith("tcp://"):
            raise SpecError(f"scheduler={scheduler!r}: expected tcp://HOST:PORT")
        try:
            client = Client(scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError) as error:
            raise SpecError(f"scheduler {scheduler}: unreachable ({' '.join(str(error).split())[:200]})") from None
        with client:
            yield client
        return
    if not (isinstance(workers, int) and workers >= 1):
        raise SpecError(f"workers={workers!r}: must be an integer >= 1")
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", worker_dashboard_address=None, silence_logs=40,
                      death_timeout=connect_timeout) as cluster, \
            Client(cluster, timeout=connect_timeout) as client:
        client.wait_for_workers(workers, timeout=connect_timeout)
        yield client


def run_campaign(spec: CampaignSpec, client: Any = None, *, workers: int = 1, scheduler: str | None = None,
                 progress: bool = True, stall_timeout: float = STALL_TIMEOUT,
                 on_chunk: Callable[[int, int], None] | None = None,
                 plans: Sequence[Prepared] | None = None, priority: int = 0) -> CampaignResult:
    """Run every trial of ``spec`` on ``client`` (else on one from :func:`connect`, closed at the end).

    ``on_chunk(done, total)`` is called after each finished chunk with the trials done so far.
    ``plans``: one :class:`Prepared` per cell, planned elsewhere (e.g. by the planner node, so
    that the trials run exactly the plans it served), instead of the experiment's ``prepare``.
    ``priority``: Dask's, over other campaigns on the same client (higher first; a thread per
    campaign runs them at once).
    """
    if plans is not None and len(plans) != len(spec.cells):
        raise SpecError(f"plans: {len(plans)} given for {len(spec.cells)} cells")
    if client is not None:
        return _run(spec, client, progress, stall_timeout, on_chunk, plans, priority)
    with connect(scheduler, workers) as own:
        return _run(spec, own, progress, stall_timeout, on_chunk, plans, priority)


def _run(spec: CampaignSpec, client: Any, progress: bool, stall_timeout: float,
         on_chunk: Callable[[int, int], None] | None, given: Sequence[Prepared] | None,
         priority: int = 0) -> CampaignResult:
    from distributed import wait  # dask (~1 s of start-up): only a campaign's run needs it

    start = time.perf_counter()
    n_workers = len(client.scheduler_info().get("workers", {}))
    if given is None:
        plans = [client.submit(_prepare, spec.experiment, cell, pure=False, priority=priority)
                 for cell in spec.cells]
    else:   # sent to the workers once, not with every chunk
        plans = client.scatter(list(given), broadcast=True, hash=False)
    pending = {}
    for c, (cell, plan) in enumerate(zip(spec.cells, plans)):
        for a, b in spec.chunks():
            pending[client.submit(_run_chunk, spec.experiment, cell, plan, spec.seed, a, b, pure=False,
                                  priority=priority)] = c
    tasks = (len(plans) if given is None else 0) + len(pending)
    per_cell: list[dict[int, list[dict[str, bool]]]] = [{} for _ in spec.cells]
    done = 0
    bar = Progress(spec.experiment, bar=progress)
    bar.total(spec.total_trials)
    try:
        while pending:
            try:
                finished, _ = wait(list(pending), timeout=stall_timeout, return_when="FIRST_COMPLETED")
            except TimeoutError:
                raise CampaignError(f"no task finished within {stall_timeout:g} s "
                                    f"({done}/{spec.total_trials} trials done)") from None
            for future in finished:
                cell = pending.pop(future)
                try:
                    first, outcomes = future.result(timeout=stall_timeout)
                except Exception as error:  # noqa: BLE001 - a task's own error, reported in one line
                    raise CampaignError(f"a task of cell {cell} failed: {type(error).__name__}: "
                                        f"{' '.join(str(error).split())[:300]}") from error
                per_cell[cell][first] = outcomes
                done += len(outcomes)
                bar.advance(len(outcomes))
                if on_chunk is not None:
                    on_chunk(done, spec.total_trials)
        prepared = [plan.result(timeout=stall_timeout) for plan in plans]
    finally:
        bar.close()
        client.cancel(list(pending) + plans)
    elapsed = time.perf_counter() - start
    cells = []
    for cell, prep, chunks in zip(spec.cells, prepared, per_cell):
        rows = [o for first in sorted(chunks) for o in chunks[first]]
        events = sorted(prep.predicted)
        cells.append(CellResult(cell, prep, {e: np.array([bool(o[e]) for o in rows]) for e in events}))
    scheduler = str(client.scheduler.address) if client.scheduler is not None else ""
    return CampaignResult(spec, cells, n_workers, scheduler, elapsed, tasks)
