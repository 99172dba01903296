"""ros.service_call: a lost first answer is asked for again; the first answer to any copy wins."""
import pytest

pytest.importorskip("rclpy")
from puma_uncertainty.ros.service_call import ServiceCallError, call_service  # noqa: E402


class _Future:
    def __init__(self) -> None:
        self.value = None

    def done(self) -> bool:
        return self.value is not None

    def result(self):
        return self.value


class _Client:
    """Answers the ``answered``-th request (0-based) only; None: never; ``available`` as given."""

    srv_name = "/fake/service"

    def __init__(self, answered: int | None, available: bool = True) -> None:
        self.answered, self.available = answered, available
        self.requests: list[_Future] = []
        self.removed: list[_Future] = []

    def wait_for_service(self, timeout_sec: float) -> bool:
        return self.available

    def call_async(self, request):
        future = _Future()
        if len(self.requests) == self.answered:
            future.value = f"answer to {request}"
        self.requests.append(future)
        return future

    def remove_pending_request(self, future) -> None:
        self.removed.append(future)


def test_a_lost_answer_is_asked_for_again():
    client = _Client(answered=2)
    assert call_service(client, "ping", timeout=5.0, attempt=0.01) == "answer to ping"
    assert len(client.requests) == 3 and client.removed == client.requests[:2]


def test_the_first_answer_needs_no_second_request():
    client = _Client(answered=0)
    assert call_service(client, "ping", timeout=5.0, attempt=0.01) == "answer to ping"
    assert len(client.requests) == 1 and client.removed == []


def test_no_answer_and_no_service_are_errors_that_say_so():
    client = _Client(answered=None)
    with pytest.raises(ServiceCallError, match="no answer within 0.05 s"):
        call_service(client, "ping", timeout=0.05, attempt=0.02)
    assert len(client.requests) >= 2 and client.removed == client.requests
    with pytest.raises(RuntimeError, match="not available"):   # also a TimeoutError
        call_service(_Client(answered=0, available=False), "ping", timeout=0.05)
    assert issubclass(ServiceCallError, TimeoutError)
