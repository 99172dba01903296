"""ros.sim_answers: puma_sim's answers read back; a plan waited for until it is all queued."""
import pytest

from puma_uncertainty.ros.sim_answers import QueueTimeout, answer_queued, answer_time, wait_queued


def test_answers_are_read_back():
    assert answer_time("reset at t = 12.340000 s") == 12.34
    assert answer_time("paused at t = 0.020000 s, 152 commands queued") == 0.02
    assert answer_queued("paused at t = 0.020000 s, 152 commands queued") == 152
    assert answer_time("refused") is None and answer_queued("reset at t = 1.0 s") is None


def test_wait_queued_asks_until_the_plan_is_all_in():
    answers = iter(["paused at t = 1.0 s, 3 commands queued", "paused at t = 1.0 s, 7 commands queued"])
    asked = []
    wait_queued(lambda: asked.append(1) or next(answers), 7, timeout=5.0, wait=lambda s: None)
    assert len(asked) == 2
    with pytest.raises(QueueTimeout, match="queued 3 of 7"):   # also a RuntimeError and a TimeoutError
        wait_queued(lambda: "paused at t = 1.0 s, 3 commands queued", 7, timeout=0.01)
    with pytest.raises(RuntimeError, match="no queue length"):
        wait_queued(lambda: "paused at t = 1.0 s", 1, timeout=1.0)
    assert issubclass(QueueTimeout, TimeoutError) and issubclass(QueueTimeout, RuntimeError)
