"""Reading puma_sim's ``~/reset`` and ``~/set_paused`` answers, and waiting for a queued plan.

puma_sim answers ``reset at t = 12.340000 s`` and ``paused at t = 12.340000 s, 152 commands
queued``: the sim time a timeline is relative to, and how many future-stamped commands it holds.
A client that publishes a plan while the sim is paused resumes only once the queue holds all of
it (:func:`wait_queued`): its acknowledgement by DDS comes before puma_sim's callbacks queue it.
"""
from __future__ import annotations

import re
import time
from collections.abc import Callable

__all__ = ["QueueTimeout", "answer_queued", "answer_time", "wait_queued"]

_TIME = re.compile(r"t = ([0-9.eE+-]+) s")
_QUEUED = re.compile(r"(\d+) commands queued")


def answer_time(message: str) -> float | None:
    """The sim time [s] an answer names, None without one."""
    match = _TIME.search(message)
    return float(match.group(1)) if match else None


def answer_queued(message: str) -> int | None:
    """The queue length a ``~/set_paused`` answer names, None without one."""
    match = _QUEUED.search(message)
    return int(match.group(1)) if match else None


class QueueTimeout(TimeoutError, RuntimeError):
    """puma_sim did not hold the expected commands in time."""


def wait_queued(ask_paused: Callable[[], str], expected: int, timeout: float,
                wait: Callable[[float], object] = time.sleep) -> None:
    """Until ``ask_paused()`` (a ``~/set_paused`` true call: the sim stays paused) answers at least
    ``expected`` commands queued; RuntimeError without a count, :class:`QueueTimeout` after
    ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while True:
        message = ask_paused()
        queued = answer_queued(message)
        if queued is None:
            raise RuntimeError(f"puma_sim's set_paused answer {message!r} has no queue length")
        if queued >= expected:
            return
        if time.monotonic() > deadline:
            raise QueueTimeout(f"puma_sim queued {queued} of {expected} commands within {timeout} s")
        wait(0.002)
