"""The CLI's deadline (api/deadline.py): the work's own outcome in time, OutOfTime after it."""

from __future__ import annotations

import threading
import time

import pytest

from api.deadline import Deadline, OutOfTime


def test_work_in_time_gives_its_value_and_its_errors() -> None:
    assert Deadline(30.0).run(lambda: "answer") == "answer"
    with pytest.raises(ZeroDivisionError):
        Deadline(30.0).run(lambda: 1 / 0)


def test_without_a_budget_the_work_runs_here() -> None:
    assert Deadline(None).run(threading.current_thread) is threading.current_thread()


def test_work_past_the_budget_is_out_of_time_and_ends_at_its_next_checkpoint() -> None:
    deadline = Deadline(0.05)
    ended = threading.Event()

    def work() -> None:
        try:
            while True:
                time.sleep(0.01)
                deadline.checkpoint()
        finally:
            ended.set()

    t0 = time.perf_counter()
    with pytest.raises(OutOfTime) as info:
        deadline.run(work)
    assert 0.04 <= time.perf_counter() - t0 < 5.0  # it waited for the deadline, not for the work
    assert info.value.budget_s == 0.05
    assert ended.wait(5.0)  # abandoned at a checkpoint, not left running


@pytest.mark.parametrize("budget", [0.0, -1.0, float("nan"), float("inf")])
def test_a_budget_is_a_finite_positive_number_of_seconds(budget: float) -> None:
    with pytest.raises(ValueError, match="seconds"):
        Deadline(budget)
