"""Calling a service from a node that another thread spins, robust to a lost first answer.

``wait_for_service`` is true once the server's request reader matched the client, but the
server's response writer may not have matched the client's reader yet: that answer is lost and
the call waits forever (1 run in 4 of a test that sets parameters through a fresh client).  The
request is sent again every ``attempt`` seconds, and the first answer to any of the copies is
taken; the project's requests (parameters, pause, reset, plan, fit) are safe to repeat.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

__all__ = ["ServiceCallError", "call_service"]


class ServiceCallError(TimeoutError, RuntimeError):
    """The service is not available, or did not answer in time."""


def call_service(client: Any, request: Any, timeout: float, attempt: float = 5.0,
                 wait: Callable[[float], Any] = time.sleep) -> Any:
    """The answer of ``client``'s service to ``request`` within ``timeout`` [s], asked again every
    ``attempt`` [s] without one; ``wait(seconds)`` passes the time between looks (the default
    sleeps: an executor in another thread spins the node)."""
    if not client.wait_for_service(timeout_sec=timeout):
        raise ServiceCallError(f"service {client.srv_name} not available")
    deadline = time.monotonic() + timeout
    futures = []
    while True:
        futures.append(client.call_async(request))
        retry = min(time.monotonic() + attempt, deadline)
        while time.monotonic() < retry:
            for future in futures:
                if future.done():
                    for other in futures:   # (an answer to a copy would only be dropped)
                        if other is not future:
                            client.remove_pending_request(other)
                    return future.result()
            wait(0.002)
        if time.monotonic() >= deadline:
            for future in futures:
                client.remove_pending_request(future)
            raise ServiceCallError(f"service {client.srv_name}: no answer within {timeout:g} s")
