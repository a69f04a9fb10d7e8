"""The ``roadheader`` command line: plan, simulate, tune, serve, compare.

``roadheader plan --start X_M,Y_M,HEADING_DEG [--config request.json] [--json]`` prints a
table of steps and metrics, or with ``--json`` the plan exactly as ``POST /v1/plans`` answers.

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

Exit codes: 0 success, 2 invalid input, 3 infeasible plan, 4 solver (or filter) failure, 5 out
of time. Progress bars go to stderr, and only when it is a terminal, so stdout stays clean.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from pydantic import ValidationError
from tqdm import tqdm

from api.deadline import Deadline, OutOfTime
from api.schemas import PlanOut, PlanRequestModel, plan_id_for, plan_out
from api.sim_wire import simulation_json
from planner.model.errors import (
    FilterDiverged,
    InvalidGeometry,
    InvalidParameter,
    PlanInfeasible,
    SolverFailed,
)
from planner.model.problem import Quality
from planner.planning.search import PLANNER_NAMES, plan_with, warm_up
from planner.sim import tuning
from planner.sim.scenarios import SCENARIOS, scenario
from planner.sim.simulation import (
    RUN_METRICS,
    SimulationConfig,
    SimulationResult,
    Summary,
    run_seeds,
    summarise,
)
from planner.sim.tuning import Trial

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


def _parse_start(text: str) -> dict[str, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise CliError(f"--start: expected X_M,Y_M,HEADING_DEG, got {text!r}")
    try:
        x, y, h = (float(p) for p in parts)
    except ValueError as exc:
        raise CliError(f"--start: not numbers: {text!r}") from exc
    return {"x_m": x, "y_m": y, "heading_deg": h}


def _load_config(path: str | None) -> dict[str, Any]:
    if path is None:
        return {}
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise CliError(f"--config: cannot read {path}: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise CliError(f"--config: {path} line {exc.lineno}: {exc.msg}") from exc
    if not isinstance(data, dict):
        raise CliError(f"--config: {path} must hold a JSON object (a POST /v1/plans body)")
    return data


def _validation_message(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(body)"
        lines.append(f"{loc}: {err['msg']}")
    return "invalid request: " + "; ".join(lines)


def build_request(start: str | None, config: str | None) -> PlanRequestModel:
    """The plan request from ``--config`` with ``--start`` overriding its start."""
    body = _load_config(config)
    if start is not None:
        body["start"] = _parse_start(start)
    if "start" not in body:
        raise CliError("--start is required (or a 'start' in --config)")
    try:
        return PlanRequestModel.model_validate(body)
    except ValidationError as exc:
        raise CliError(_validation_message(exc)) from exc


# --- the time budget ---------------------------------------------------------------------------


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


# --- plan --------------------------------------------------------------------------------------

QUALITY_CHOICES = ("fast", "best")
QUALITY_HELP = (
    "best (default): refine the NLP's plan on the exact derived area, never worse, seconds; "
    "fast: the NLP's plan alone (tens of ms, the HTTP default). Overrides the --config body's "
    "quality."
)


def run_plan(body: PlanRequestModel, planner: str) -> PlanOut:
    """Plan a validated body; planner errors become CliError with their exit code."""
    try:
        result = plan_with(body.to_planner(), planner)
    except (InvalidParameter, InvalidGeometry) as exc:
        raise CliError(f"invalid request: {exc}") from exc
    except PlanInfeasible as exc:
        raise CliError(f"infeasible: {exc.message}", EXIT_INFEASIBLE) from exc
    except SolverFailed as exc:
        raise CliError(f"solver failed: {exc.message}", EXIT_SOLVER) from exc
    return plan_out(result, plan_id_for(body, planner))


def format_plan(out: PlanOut) -> str:
    """A readable table of the steps and the metrics."""
    head = (
        f"{'step':>4} {'section':<10} {'v [m]':>7} {'turn [deg]':>10} {'x [m]':>8} {'y [m]':>8} "
        f"{'heading [deg]':>13} {'wL [rpm]':>9} {'wR [rpm]':>9}"
    )
    rows = [head, "-" * len(head)]
    for s in out.steps:
        rows.append(
            f"{s.index:>4} {s.section:<10} {s.v_m_per_step:>7.3f} {s.turn_deg_per_step:>10.3f} "
            f"{s.pose.x_m:>8.3f} {s.pose.y_m:>8.3f} {s.pose.heading_deg:>13.3f} "
            f"{s.wheel_speeds.left_rpm:>9.4f} {s.wheel_speeds.right_rpm:>9.4f}"
        )
    m = out.metrics
    rows += [
        "",
        f"planner                 {out.planner} ({out.solver.status}, "
        f"{out.solver.solve_time_ms:.1f} ms, {len(out.solver.candidates)} candidate solves)",
        f"transition steps        {m.transition_steps}",
        f"swept area              {m.swept_area_m2:.3f} m^2",
        f"derived area            {m.derived_area_m2:.3f} m^2 "
        f"(left {m.overcut_left_m2:.3f}, right {m.overcut_right_m2:.3f})",
        f"final lateral error     {m.final_lateral_error_m:.4f} m",
        f"final heading error     {m.final_heading_error_deg:.3f} deg",
        f"head crossed the line   {'yes' if m.head_crossed_centre_line else 'no'}",
    ]
    return "\n".join(rows)


def with_quality(body: PlanRequestModel, quality: Quality | None) -> PlanRequestModel:
    """``body`` with ``--quality`` applied: the flag wins, then the body's own field, then
    "best" (the CLI's default; the HTTP default is "fast", docs/api.md)."""
    if quality is None and "quality" in body.model_fields_set:
        return body
    return body.model_copy(update={"quality": quality or "best"})


def _cmd_plan(args: argparse.Namespace) -> int:
    body = with_quality(build_request(args.start, args.config), args.quality)
    deadline = deadline_of(args)
    if args.planner == "optimal":  # the baselines need no solver
        build_solvers(deadline, [body.limits.max_steps])
    out = within(deadline, "the plan", lambda: run_plan(body, args.planner))
    if args.json:
        print(out.model_dump_json(indent=2))
    else:
        print(format_plan(out))
    return 0


# --- simulate ----------------------------------------------------------------------------------

MAX_SIM_STEPS = 500
"""Longest run ``--steps`` accepts [steps]."""


def _progress(total: int, desc: str, quiet: bool, unit: str = "run") -> tqdm:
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
def _planner_errors() -> Iterator[None]:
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


def scenario_config(name: str, steps: int | None = None) -> SimulationConfig:
    """The named scenario (``--steps`` overriding its run length); unknown names are CliError."""
    if name not in SCENARIOS:
        raise CliError(f"unknown scenario {name!r}; one of: {', '.join(sorted(SCENARIOS))}")
    if steps is not None and not 1 <= steps <= MAX_SIM_STEPS:
        raise CliError(f"--steps: must be in [1, {MAX_SIM_STEPS}], got {steps}")
    with _planner_errors():
        return scenario(name) if steps is None else scenario(name, steps=steps)


def _seed_range(first: int, count: int) -> list[int]:
    if count < 1:
        raise CliError(f"--seeds: must be at least 1, got {count}")
    if first < 0:
        raise CliError(f"--first-seed: must be >= 0, got {first}")
    return list(range(first, first + count))


def _stat(x: float, width: int = 11) -> str:
    return f"{x:>{width}.4f}" if math.isfinite(x) else f"{'-':>{width}}"


_TABLE_METRICS = (*RUN_METRICS, "wheel_speed_max_change_rpm", "filter_repairs", "slip_error")


def format_summary(name: str, config: SimulationConfig, summary: dict[str, Summary]) -> str:
    """The summary table of a multi-seed run (one row per metric)."""
    share = summary["converged_share"]
    head = f"{'metric':<28} {'mean':>11} {'std':>11} {'worst':>11} {'runs':>5}"
    rows = [
        f"scenario {name}: {share.count} seeds, up to {config.steps} steps of "
        f"{config.request.limits.step_duration_s:g} s, filter {config.filter.kind}"
        + (", oracle" if config.oracle else ""),
        "",
        head,
        "-" * len(head),
    ]
    for metric in _TABLE_METRICS:
        s = summary[metric]
        rows.append(f"{metric:<28} {_stat(s.mean)} {_stat(s.std)} {_stat(s.worst)} {s.count:>5}")
    converged = round(share.mean * share.count)
    rows += [
        "",
        f"converged share              {share.mean:.3f} ({converged} of {share.count} runs)",
        "worst = the largest value over the seeds (the smallest for mean_step_m);",
        "converged_step is over the runs that converged (its 'runs' column).",
    ]
    return "\n".join(rows)


def run_simulation(
    name: str,
    seeds: Sequence[int],
    steps: int | None = None,
    quiet: bool = False,
    deadline: Deadline | None = None,
) -> tuple[SimulationConfig, list[SimulationResult]]:
    """Run scenario ``name`` once per seed, with a progress bar unless ``quiet``, within the
    deadline (none: wait)."""
    config = scenario_config(name, steps)
    deadline = deadline or Deadline(None)
    build_solvers(deadline, [config.request.limits.max_steps])

    def work() -> list[SimulationResult]:
        with _progress(len(seeds), f"simulate {name}", quiet) as bar, _planner_errors():

            def done(_: SimulationResult) -> None:
                deadline.checkpoint()
                bar.update()

            return run_seeds(config, seeds, on_result=done)

    return config, within(deadline, "the simulation", work)


def _cmd_simulate(args: argparse.Namespace) -> int:
    seeds = _seed_range(args.first_seed, args.seeds)
    if args.plot is not None:
        from api.plots import check_plot_path  # matplotlib only when a plot is asked for

        try:
            check_plot_path(args.plot)
        except ValueError as exc:
            raise CliError(f"--plot: {exc}") from exc
    deadline = deadline_of(args)
    config, results = run_simulation(args.scenario, seeds, args.steps, args.json, deadline)
    if args.plot is not None:
        from api.plots import plot_simulation

        try:
            path = plot_simulation(results[0], args.plot)
        except (OSError, ValueError) as exc:
            raise CliError(f"--plot: cannot write {args.plot}: {exc}") from exc
        print(f"roadheader: plot of seed {seeds[0]} written to {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(simulation_json(args.scenario, results), indent=2, allow_nan=False))
    else:
        print(format_summary(args.scenario, config, summarise([r.metrics for r in results])))
    return 0


# --- tune --------------------------------------------------------------------------------------


def tune(
    config: SimulationConfig,
    seeds: Sequence[int],
    trials: int,
    seed: int,
    quiet: bool = False,
    deadline: Deadline | None = None,
) -> list[Trial]:
    """The gain search of planner.sim.tuning with a progress bar and CLI error mapping, within the
    deadline (none: wait)."""
    deadline = deadline or Deadline(None)
    build_solvers(deadline, [config.request.limits.max_steps])

    def work() -> list[Trial]:
        with _planner_errors(), _progress(trials * len(seeds), "tune", quiet) as bar:

            def done() -> None:
                deadline.checkpoint()
                bar.update()

            return tuning.tune(config, seeds, trials, seed, on_run=done)

    return within(deadline, "the gain search", work)


def format_trials(name: str, seeds: Sequence[int], trials: list[Trial], seed: int) -> str:
    """The top five candidates, the default for comparison, and the best gains."""
    ranked = sorted(trials, key=lambda t: t.score)  # stable: the default wins a tie
    head = (
        f"{'rank':>4} {'trial':>5} {'k1':>6} {'k2':>6} {'k_lat':>6} {'eps1':>7} {'eps2':>7} "
        f"{'lateral [m]':>11} {'along [m]':>10} {'converged':>9} {'score [m]':>10}"
    )

    def row(rank: str, t: Trial) -> str:
        g = t.gains
        return (
            f"{rank:>4} {t.index:>5} {g.k1:>6.3f} {g.k2:>6.3f} {g.k_lateral:>6.3f} "
            f"{g.eps1:>7.4f} {g.eps2:>7.4f} {t.lateral_m:>11.4f} {t.along_m:>10.4f} "
            f"{t.converged_share:>9.2f} {t.score:>10.4f}"
        )

    default = trials[0]
    best = ranked[0]
    rows = [
        f"random search over ControllerGains on {name}, seeds {seeds[0]}..{seeds[-1]}: "
        f"{len(trials)} candidates, the default gains (trial 0) then {len(trials) - 1} uniform "
        f"draws with --seed {seed} (the same --seed gives the same candidates and scores)",
        tuning.SCORE_HELP,
        "",
        head,
        "-" * len(head),
    ]
    rows += [row(str(r + 1), t) for r, t in enumerate(ranked[:5])]
    rows += [row("dflt", default), ""]
    g = best.gains
    rows += [
        f"best score     {best.score:.6f} m (trial {best.index})",
        f"default score  {default.score:.6f} m (trial 0)",
        f"best gains     k1={g.k1:.4f} k2={g.k2:.4f} k_lateral={g.k_lateral:.4f} "
        f"eps1={g.eps1:.5f} eps2={g.eps2:.5f} (delta1={g.delta1:g}, delta2={g.delta2:g})",
    ]
    return "\n".join(rows)


def _cmd_tune(args: argparse.Namespace) -> int:
    if args.trials < 1:
        raise CliError(f"--trials: must be at least 1, got {args.trials}")
    seeds = _seed_range(0, args.seeds)
    deadline = deadline_of(args)
    config = scenario_config(args.scenario)
    trials = tune(config, seeds, args.trials, args.seed, deadline=deadline)
    print(format_trials(args.scenario, seeds, trials, args.seed))
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise CliError(f"--port: must be in 1..65535, got {args.port}")
    from api.main import serve  # the web stack loads only for this command
    from api.settings import SettingsError

    try:
        serve(args.host, args.port)
    except SettingsError as exc:
        raise CliError(str(exc)) from exc
    return 0


# --- compare -----------------------------------------------------------------------------------

DEFAULT_COMPARE_SEEDS = 20
"""Closed-loop runs per variant when neither ``--seeds`` nor the scenario file says."""


def _cmd_compare(args: argparse.Namespace) -> int:
    from api import compare  # the comparison loads matplotlib (api.report) only for this command

    if args.seeds is not None and not 1 <= args.seeds <= compare.MAX_SEEDS:
        raise CliError(f"--seeds: must be in [1, {compare.MAX_SEEDS}], got {args.seeds}")
    try:
        scenario = compare.load_scenario(args.scenario)
    except compare.ScenarioError as exc:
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

        with _progress(len(variants), "plan", False, unit="variant") as bar:
            planned = compare.plan_variants(variants, on_plan=done)
        runs = sum(o.plan is not None for o in planned) * len(seeds)
        with _progress(runs, "simulate", False) as bar:
            return compare.simulate_outcomes(planned, seeds, on_run=done)

    outcomes = within(deadline, "the comparison", work)
    print(f"{scenario.title}\n")
    print(compare.format_table([o.table for o in outcomes]))
    from api.report import write_report

    try:
        written = write_report(out_dir, scenario, outcomes, command=args.command_line, seeds=seeds)
    except OSError as exc:
        raise CliError(f"--out: cannot write to {out_dir}: {exc.strerror or exc}") from exc
    names = ", ".join(p.name for p in written)
    print(f"roadheader: wrote {names} to {out_dir}", file=sys.stderr)
    return 0


def _add_time_budget(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--time-budget-s",
        type=float,
        metavar="SECONDS",
        help=f"wall-time budget of {what}, counted after the solvers are built; when it runs "
        "out the command exits 5 (default: none, wait for the answer)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="roadheader",
        description="Path-correction planning for boom roadheaders.",
        epilog=EXIT_CODES,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "plan",
        help="plan a correction back onto the centre line",
        description="Plan a correction. Negative numbers: write --start=-1.0,0,90.",
        epilog=EXIT_CODES,
    )
    p.add_argument("--start", help="start pose X_M,Y_M,HEADING_DEG (mine frame)")
    p.add_argument("--config", help="JSON file with a POST /v1/plans body")
    p.add_argument("--json", action="store_true", help="print the POST /v1/plans answer")
    p.add_argument("--planner", default="optimal", choices=PLANNER_NAMES)
    p.add_argument("--quality", choices=QUALITY_CHOICES, help=QUALITY_HELP)
    _add_time_budget(p, "the plan")
    p.set_defaults(func=_cmd_plan)

    names = ", ".join(sorted(SCENARIOS))
    sim = sub.add_parser(
        "simulate",
        help="run a closed-loop scenario over many seeds",
        description=(
            "Track the scenario's plan against a simulated machine once per seed (the initial "
            "plan is shared) and print mean, std and worst of every run metric. Scenarios: "
            f"{names}."
        ),
        epilog=EXIT_CODES,
    )
    sim.add_argument("--scenario", required=True, metavar="NAME", help=f"one of: {names}")
    sim.add_argument("--seeds", type=int, default=20, metavar="N", help="runs (default 20)")
    sim.add_argument(
        "--first-seed", type=int, default=0, metavar="S", help="seeds S..S+N-1 (default 0)"
    )
    sim.add_argument(
        "--steps", type=int, metavar="K", help="run length [steps] (default: the scenario's)"
    )
    sim.add_argument(
        "--plot", metavar="FILE", help="draw the first seed's run (.png, .svg, ... by extension)"
    )
    sim.add_argument("--json", action="store_true", help="print the runs and summary as JSON")
    _add_time_budget(sim, "all the runs")
    sim.set_defaults(func=_cmd_simulate)

    tn = sub.add_parser(
        "tune",
        help="search the controller gains by simulation",
        description=(
            "Random search over ControllerGains (k1, k2 in [0.3, 0.98], k_lateral in [0.25, 3], "
            "eps1 in [0, 0.05], eps2 in [0, 0.01]): the default gains are the first candidate, "
            "the rest are drawn uniformly with --seed, so a run is reproducible. Every candidate "
            f"runs the scenario on seeds 0..N-1 from one shared initial plan. {tuning.SCORE_HELP}. "
            "Prints the top 5 candidates and the default's score."
        ),
        epilog=EXIT_CODES,
    )
    tn.add_argument(
        "--scenario",
        default="traj1-noisy-svdukf",
        metavar="NAME",
        help=f"one of: {names} (default traj1-noisy-svdukf)",
    )
    tn.add_argument("--seeds", type=int, default=20, metavar="N", help="runs per candidate (20)")
    tn.add_argument(
        "--trials", type=int, default=30, metavar="T", help="candidates, default included (30)"
    )
    tn.add_argument("--seed", type=int, default=0, metavar="S", help="random-search seed (0)")
    _add_time_budget(tn, "the whole search")
    tn.set_defaults(func=_cmd_tune)

    sv = sub.add_parser(
        "serve",
        help="run the HTTP service (settings from ROADHEADER_* environment variables)",
        description="Run the HTTP planning service under uvicorn; docs/api.md lists the settings.",
    )
    sv.add_argument("--host", default="127.0.0.1", help="interface to listen on")
    sv.add_argument("--port", type=int, default=8000, help="TCP port")
    sv.set_defaults(func=_cmd_serve)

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
        epilog=EXIT_CODES,
    )
    cp.add_argument("scenario", metavar="SCENARIO.toml", help="the scenario file")
    cp.add_argument(
        "--out", default="compare-out", metavar="DIR", help="output directory (./compare-out)"
    )
    cp.add_argument(
        "--seeds",
        type=int,
        metavar="N",
        help=f"closed-loop runs per variant (default: the file's seeds, else "
        f"{DEFAULT_COMPARE_SEEDS})",
    )
    cp.add_argument("--no-sim", action="store_true", help="plan only, no closed-loop runs")
    cp.add_argument(
        "--quality",
        choices=QUALITY_CHOICES,
        help="quality of the variants that do not set one (default best; see plan --quality)",
    )
    _add_time_budget(cp, "planning and simulating every variant (writing the report excluded)")
    cp.set_defaults(func=_cmd_compare)
    return parser


def main(argv: list[str] | None = None) -> int:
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
