"""What every ``roadheader`` command shares: the exit codes and ``CliError``, the parser (help
with every option's default, a hint for a value that starts with '-'), the time budget
(``--time-budget-s``), progress bars on stderr, and planner errors as exit codes."""

from __future__ import annotations

import argparse
import itertools
import re
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, NoReturn, TypeVar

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

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2
EXIT_INFEASIBLE, EXIT_SOLVER, EXIT_OUT_OF_TIME = 3, 4, 5
EXIT_MEANINGS = {
    EXIT_OK: "success",
    EXIT_FAILED: "the service failed after its start began (its log says why)",
    EXIT_INVALID: "invalid input (a bad option, file, request field or setting)",
    EXIT_INFEASIBLE: "infeasible (no plan meets the requirements)",
    EXIT_SOLVER: "solver or filter failure",
    EXIT_OUT_OF_TIME: "out of time (--time-budget-s ran out)",
}
"""What each exit code of ``roadheader`` means: the one source of every ``--help`` epilog."""


def exit_codes(*codes: int) -> str:
    """The epilog of a command that exits with ``codes``: ``exit codes: 0 success, ...``."""
    return "exit codes: " + ", ".join(f"{code} {EXIT_MEANINGS[code]}" for code in codes)


EXIT_CODES = exit_codes(EXIT_OK, EXIT_INVALID, EXIT_INFEASIBLE, EXIT_SOLVER, EXIT_OUT_OF_TIME)
"""The exit codes of a command that plans or simulates (every code but the service's 1)."""
T = TypeVar("T")


# --- the parser --------------------------------------------------------------------------------


_SAYS_DEFAULT = re.compile(r"\(default\b|default:")
_EXPECTED_ONE = re.compile(r"argument (?P<names>\S+): expected one argument")
_NEGATIVE_START = re.compile(r"-\.?\d")


class HelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, unless the help already says it: ``(default:
    X)``, or ``(default: off)`` for a flag. An option whose default is None says in words what
    happens without it (``default: none, wait for the answer``)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            _SAYS_DEFAULT.search(text)
            or action.required
            or not action.option_strings
            or action.default in (None, argparse.SUPPRESS)
        ):
            return text
        if action.nargs == 0:  # a flag: store_true and the like
            return f"{text} (default: {'on' if action.default else 'off'})"
        return f"{text} (default: %(default)s)"


def dash_value_hint(message: str, arg_strings: list[str]) -> str:
    """How to pass a value that starts with '-' (argparse took it for an option), for the
    "expected one argument" ``message`` about ``arg_strings``; "" for any other message.

    >>> dash_value_hint("argument --start: expected one argument", ["--start", "-1.0,0,90"])
    "; a value starting with '-' needs '=': write --start=-1.0,0,90"
    """
    match = _EXPECTED_ONE.fullmatch(message)
    if match is None:
        return ""
    names = [n for n in match["names"].split("/") if n.startswith("--")]
    for given, value in itertools.pairwise(arg_strings):
        name = next((n for n in names if len(given) > 2 and n.startswith(given)), None)
        if name is not None and _NEGATIVE_START.match(value):
            return f"; a value starting with '-' needs '=': write {name}={value}"
    return ""


class CliParser(argparse.ArgumentParser):
    """The parser of ``roadheader`` and of each command: help by ``HelpFormatter``, and an
    option whose value starts with '-' (``--start -1.0,0,90``) gets a hint in its error."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self._arg_strings: list[str] = []

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        self._arg_strings = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> NoReturn:
        super().error(message + dash_value_hint(message, self._arg_strings))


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
        help=f"wall-time budget of {what} [s], counted after the solvers are built; when it "
        "runs out the command exits 5 (default: none, wait for the answer)",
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
