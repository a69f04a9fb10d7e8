"""What every ``roadheader`` command shares: the exit codes and ``CliError``, the time budget
(``--time-budget-s``), progress bars on stderr, and planner errors as exit codes."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import TypeVar

from tqdm import tqdm

from api.deadline import Deadline, OutOfTime
from planner.model.errors import (
    FilterDiverged,
    InvalidGeometry,
    InvalidParameter,
    PlanInfeasible,
    SolverFailed,
)
from planner.planning.search import warm_up

EXIT_INVALID, EXIT_INFEASIBLE, EXIT_SOLVER, EXIT_OUT_OF_TIME = 2, 3, 4, 5
EXIT_CODES = (
    "exit codes: 0 success, 2 invalid input, 3 infeasible (no plan meets the requirements), "
    "4 solver or filter failure, 5 out of time (--time-budget-s ran out)"
)
T = TypeVar("T")


class CliError(Exception):
    """A user error to print without a traceback, with its exit code."""

    def __init__(self, message: str, code: int = EXIT_INVALID) -> None:
        super().__init__(message)
        self.code = code


# --- the time budget ---------------------------------------------------------------------------


def add_time_budget(parser: argparse.ArgumentParser, what: str) -> None:
    """The ``--time-budget-s`` option of a command that does ``what``."""
    parser.add_argument(
        "--time-budget-s",
        type=float,
        metavar="SECONDS",
        help=f"wall-time budget of {what}, counted after the solvers are built; when it runs "
        "out the command exits 5 (default: none, wait for the answer)",
    )


def deadline_of(args: argparse.Namespace) -> Deadline:
    """The ``--time-budget-s`` of a command (none: no deadline)."""
    try:
        return Deadline(args.time_budget_s)
    except ValueError as exc:
        raise CliError(f"--time-budget-s: {exc}") from exc


def build_solvers(deadline: Deadline, step_limits: Iterable[int]) -> None:
    """Build the solvers of these step limits before the clock starts (only when there is one:
    without a deadline they are built at first use, which changes no answer)."""
    if deadline.budget_s is not None:
        for n in sorted(set(step_limits)):
            warm_up(n)


def within(deadline: Deadline, what: str, work: Callable[[], T]) -> T:
    """``work()`` within the deadline; out of time is CliError with exit code 5."""
    try:
        return deadline.run(work)
    except OutOfTime as exc:
        raise CliError(
            f"out of time: {what} {exc}; give it more time with a larger --time-budget-s, "
            "or leave --time-budget-s out to wait for the answer",
            EXIT_OUT_OF_TIME,
        ) from exc


# --- progress and errors -----------------------------------------------------------------------


def progress(total: int, desc: str, quiet: bool, unit: str = "run") -> tqdm:
    """A progress bar on stderr; off with ``quiet`` or when stderr is not a terminal."""
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=quiet or not sys.stderr.isatty(),
        leave=False,
    )


@contextmanager
def planner_errors() -> Iterator[None]:
    """Planner errors of a simulation as CliError with their exit code."""
    try:
        yield
    except (InvalidParameter, InvalidGeometry) as exc:
        raise CliError(f"invalid request: {exc}") from exc
    except PlanInfeasible as exc:
        raise CliError(f"infeasible initial plan: {exc.message}", EXIT_INFEASIBLE) from exc
    except SolverFailed as exc:
        raise CliError(f"solver failed: {exc.message}", EXIT_SOLVER) from exc
    except FilterDiverged as exc:
        raise CliError(f"filter diverged: {exc}", EXIT_SOLVER) from exc


def seed_range(first: int, count: int) -> list[int]:
    """Seeds ``first .. first + count - 1`` (``--first-seed``, ``--seeds``), checked."""
    if count < 1:
        raise CliError(f"--seeds: must be at least 1, got {count}")
    if first < 0:
        raise CliError(f"--first-seed: must be >= 0, got {first}")
    return list(range(first, first + count))
