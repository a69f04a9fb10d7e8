"""The CLI's ``--time-budget-s``: run a command's work against one wall-clock deadline.

The planner reads no clock (the same request gives the same answer at any load), so a deadline
lives here, at the edge, and its outcome is its own: ``OutOfTime``, never a different plan and
never "infeasible" or "solver failed". The work runs in a daemon thread and the caller waits
with a timeout; CasADi releases the GIL while IPOPT solves, so the wait ends at the deadline.
The work's progress callbacks call ``Deadline.checkpoint`` so that work cut off ends soon after
(a plan has no callback: it ends with its own solves, a second or so at most).

    >>> Deadline(None).run(lambda: 42)
    42
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


class OutOfTime(Exception):
    """The work did not finish within the budget."""

    def __init__(self, budget_s: float) -> None:
        super().__init__(f"did not finish within the {budget_s:g} s budget")
        self.budget_s = budget_s


class _Abandoned(Exception):
    """Raised in the work thread at a checkpoint after the deadline: nobody waits for it."""


class Deadline:
    """A wall-clock budget [s] for one piece of work; ``None``: wait for the answer."""

    def __init__(self, budget_s: float | None) -> None:
        if budget_s is not None and not (math.isfinite(budget_s) and budget_s > 0):
            raise ValueError(f"must be a finite number of seconds > 0, got {budget_s!r}")
        self.budget_s = budget_s
        self._expired = threading.Event()

    def checkpoint(self) -> None:
        """End the work here if the deadline has passed (call it from progress callbacks)."""
        if self._expired.is_set():
            raise _Abandoned

    def run(self, work: Callable[[], T]) -> T:
        """``work()``'s value or exception; ``OutOfTime`` when the budget runs out first.

        The clock starts here: build what the work needs (solvers) before calling this.
        """
        if self.budget_s is None:
            return work()
        values: list[T] = []
        errors: list[BaseException] = []

        def target() -> None:
            try:
                values.append(work())
            except _Abandoned:
                pass
            except BaseException as exc:  # handed to the waiting thread, which re-raises it
                errors.append(exc)

        thread = threading.Thread(target=target, name="roadheader-work", daemon=True)
        thread.start()
        thread.join(self.budget_s)
        if thread.is_alive():
            self._expired.set()
            raise OutOfTime(self.budget_s)
        if errors:
            raise errors[0]
        return values[0]
