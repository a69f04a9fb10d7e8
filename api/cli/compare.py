"""``roadheader compare``: plan (and simulate) every variant of a scenario file, print the
comparison table, and write the table, the figures and an HTML report to ``--out``
(``api.compare``, ``api.report``; docs/comparing-trajectories.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from api.cli.common import (
    EXIT_INVALID,
    EXIT_OK,
    EXIT_OUT_OF_TIME,
    CliError,
    add_time_budget,
    build_solvers,
    deadline_of,
    exit_codes,
    progress,
    within,
)
from api.cli.plan import QUALITY_CHOICES
from planner.model.problem import Quality

DEFAULT_COMPARE_SEEDS = 20
"""Closed-loop runs per variant when neither ``--seeds`` nor the scenario file says."""


def cmd_compare(args: argparse.Namespace) -> int:
    # loaded for this command only: the comparison's wiring (the web stack's problem types) and
    # the report (matplotlib, jinja2)
    from api import compare
    from api.compare_scenario import MAX_SEEDS, ScenarioError, load_scenario
    from api.compare_table import format_table

    if args.seeds is not None and not 1 <= args.seeds <= MAX_SEEDS:
        raise CliError(f"--seeds: must be in [1, {MAX_SEEDS}], got {args.seeds}")
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise CliError(f"invalid scenario: {exc}") from exc
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"--out: cannot create {out_dir}: {exc.strerror or exc}") from exc
    count = 0 if args.no_sim else args.seeds or scenario.seeds or DEFAULT_COMPARE_SEEDS
    seeds = list(range(count))
    quality: Quality = args.quality or "best"
    variants = compare.with_default_quality(scenario.variants, quality)
    deadline = deadline_of(args)
    build_solvers(
        deadline, [v.request.limits.max_steps for v in variants if v.planner == "optimal"]
    )

    def work() -> list[compare.Outcome]:
        def done(_: object) -> None:
            deadline.checkpoint()
            bar.update()

        with progress(len(variants), "plan", False, unit="variant") as bar:
            planned = compare.plan_variants(variants, on_plan=done)
        runs = sum(o.plan is not None for o in planned) * len(seeds)
        with progress(runs, "simulate", False) as bar:
            return compare.simulate_outcomes(planned, seeds, on_run=done)

    outcomes = within(deadline, "the comparison", work)
    print(f"{scenario.title}\n")
    print(format_table([o.table for o in outcomes]))
    from api.report import write_report

    try:
        written = write_report(out_dir, scenario, outcomes, command=args.command_line, seeds=seeds)
    except OSError as exc:
        raise CliError(f"--out: cannot write to {out_dir}: {exc.strerror or exc}") from exc
    names = ", ".join(p.name for p in written)
    print(f"roadheader: wrote {names} to {out_dir}", file=sys.stderr)
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``roadheader compare`` and its options."""
    cp = sub.add_parser(
        "compare",
        help="compare trajectory variants of a scenario file: table, figures, HTML report",
        description=(
            "Plan every variant of a TOML scenario file (a base POST /v1/plans body and "
            "variants overriding parts of it, each with a planner), simulate each over N seeds "
            "with track slip and UWB noise, print the comparison table and write table.csv, "
            "table.json, the figures (PNG and SVG) and report.html to --out. A variant without "
            "a plan gets a row with its error. docs/comparing-trajectories.md has the format."
        ),
        epilog=exit_codes(EXIT_OK, EXIT_INVALID, EXIT_OUT_OF_TIME),  # a failed variant is a row
    )
    cp.add_argument("scenario", metavar="SCENARIO.toml", help="the scenario file")
    cp.add_argument("--out", default="compare-out", metavar="DIR", help="output directory")
    cp.add_argument(
        "--seeds",
        type=int,
        metavar="N",
        help=f"closed-loop runs per variant [count] (default: the file's seeds, else "
        f"{DEFAULT_COMPARE_SEEDS})",
    )
    cp.add_argument("--no-sim", action="store_true", help="plan only, without the closed-loop runs")
    cp.add_argument(
        "--quality",
        choices=QUALITY_CHOICES,
        help="quality of the variants that do not set one (default best; see plan --quality)",
    )
    add_time_budget(cp, "planning and simulating every variant (writing the report excluded)")
    cp.set_defaults(func=cmd_compare)
