"""The ``roadheader`` command line: plan, simulate, tune, serve, compare, opcua.

``roadheader plan --start X_M,Y_M,HEADING_DEG [--config request.json|.toml] [--roadway FILE]
[--keep-out FILE] [--json]`` prints a table of steps and metrics, or with ``--json`` the plan
exactly as ``POST /v1/plans`` answers (``--roadway``: a roadway with bends, ``--keep-out``: zones).

``roadheader simulate --scenario NAME [--seeds N] [--first-seed S] [--steps K] [--plot F]
[--json]`` runs a closed-loop scenario once per seed and prints the metrics over the seeds (mean,
standard deviation, worst), or with ``--json`` the runs and the summary (``api.sim_wire``).

``roadheader tune [--scenario NAME] [--seeds N] [--trials T] [--seed S]`` searches the
controller gains by simulation (see ``tuning.SCORE_HELP``).

``roadheader compare SCENARIO.toml [--out DIR] [--seeds N] [--no-sim]`` plans (and simulates)
every variant of a scenario file, prints the comparison table, and writes the table, the figures
and an HTML report to DIR (``api.compare``, ``api.report``; docs/comparing-trajectories.md).

``plan``, ``simulate``, ``tune`` and ``compare`` take ``--time-budget-s SECONDS`` (default: none,
wait for the answer): the solvers the command needs are built first, then the clock starts, and
when it runs out the command says so and exits 5 (``api.deadline``). The answer never depends on
the budget: it is the same answer in time, or exit 5.

``simulate``, ``tune`` and ``compare`` take ``--scheduler ADDRESS`` (or
``ROADHEADER_DASK_SCHEDULER``) or ``--workers N`` to run their runs on a Dask cluster, with the
same results (``sweep``, ``api.sweeps``; docs/deployment.md).

Exit codes: 0 success, 2 invalid input, 3 infeasible plan, 4 solver (or filter) failure, 5 out
of time (``common.EXIT_MEANINGS``; each command's ``--help`` ends with its own). Every option's
help gives its unit and default, ``roadheader --version`` prints the package version, and a
value that starts with '-' without '=' (``--start -1.0,0,90``) gets a hint to write
``--start=-1.0,0,90``. Progress bars go to stderr, and only when it is a terminal, so stdout
stays clean.

This package holds the entry point (``main``, the argument parser); each command group has its
own module: ``plan``, ``simulate`` (simulate and tune), ``compare``, ``serve``, ``opcua`` (the
sessions over OPC UA, docs/deployment.md), ``sweep`` (the Dask options of simulate, tune and
compare), and ``common`` what they share (exit codes, the time budget, progress bars).
``python -m api.cli`` runs it.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from typing import cast

from api import package_version
from api.cli import compare, opcua, plan, serve, simulate
from api.cli.common import (
    EXIT_CODES,
    EXIT_INFEASIBLE,
    EXIT_INVALID,
    EXIT_OUT_OF_TIME,
    EXIT_SOLVER,
    CliError,
    CliParser,
)

__all__ = [
    "EXIT_INFEASIBLE",
    "EXIT_INVALID",
    "EXIT_OUT_OF_TIME",
    "EXIT_SOLVER",
    "CliError",
    "build_parser",
    "main",
]


def build_parser() -> argparse.ArgumentParser:
    """The ``roadheader`` parser: one sub-command per command, each with its ``func``."""
    parser = CliParser(
        prog="roadheader",
        description="Path-correction planning for boom roadheaders.",
        epilog=EXIT_CODES,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    # each command's parser is a CliParser too; the modules' add_parser take the base type
    sub = cast(
        "argparse._SubParsersAction[argparse.ArgumentParser]",
        parser.add_subparsers(dest="command", required=True),
    )
    plan.add_parser(sub)
    simulate.add_parsers(sub)
    serve.add_parser(sub)
    compare.add_parser(sub)
    opcua.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``roadheader`` with ``argv`` (default: the process's arguments); the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    args.command_line = shlex.join(["roadheader", *argv])  # the report says how it was made
    try:
        code: int = args.func(args)
    except CliError as exc:
        print(f"roadheader: {exc}", file=sys.stderr)
        return exc.code
    except BrokenPipeError:  # e.g. `roadheader plan --json | head`: the reader has gone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        return 0
    return code
