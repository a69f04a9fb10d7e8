"""Where ``roadheader compare``, ``tune`` and ``simulate`` run their runs: ``--scheduler`` (a
Dask cluster), ``--workers`` (a local one), or this process (``api.sweeps``; docs/deployment.md)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterator
from contextlib import contextmanager

from api.cli.common import CliError
from api.settings import dask_scheduler_from_env
from api.sweeps import CONNECT_TIMEOUT_S, MAX_LOCAL_WORKERS, SweepError, sweep_map
from planner.sim.sweeps import RunMap


def add_sweep_options(parser: argparse.ArgumentParser) -> None:
    """``--scheduler``, ``--workers`` and ``--scheduler-timeout-s`` of a sweeping command."""
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the sweep's plans and closed-loop runs on the Dask cluster of this scheduler, "
        "e.g. tcp://10.0.0.5:8786 (default: $ROADHEADER_DASK_SCHEDULER, else --workers, else "
        "this process); the results are the same as in this process",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help=f"run them on a local Dask cluster of N worker processes [count] "
        f"(1..{MAX_LOCAL_WORKERS}) started for this command (default: none, in this process); "
        "overrides $ROADHEADER_DASK_SCHEDULER",
    )
    parser.add_argument(
        "--scheduler-timeout-s",
        type=float,
        default=CONNECT_TIMEOUT_S,
        metavar="SECONDS",
        help=f"how long to try to reach --scheduler before exit 2 (default: {CONNECT_TIMEOUT_S:g})",
    )


@contextmanager
def sweep_of(args: argparse.Namespace) -> Iterator[RunMap]:
    """The ``RunMap`` the command's options ask for; a bad option or an unreachable scheduler
    is CliError (exit 2, one line)."""
    if args.scheduler is not None and args.workers is not None:
        raise CliError("--scheduler and --workers: give one (a cluster, or a local one)")
    if args.workers is not None and not 1 <= args.workers <= MAX_LOCAL_WORKERS:
        raise CliError(f"--workers: must be in [1, {MAX_LOCAL_WORKERS}], got {args.workers}")
    if not (math.isfinite(args.scheduler_timeout_s) and args.scheduler_timeout_s > 0):
        raise CliError(f"--scheduler-timeout-s: must be > 0, got {args.scheduler_timeout_s:g}")
    scheduler = args.scheduler
    if scheduler is None and args.workers is None:
        scheduler = dask_scheduler_from_env()
    try:
        with sweep_map(scheduler, args.workers, args.scheduler_timeout_s) as map_runs:
            yield map_runs
    except SweepError as exc:
        raise CliError(str(exc)) from exc
