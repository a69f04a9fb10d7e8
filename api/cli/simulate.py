"""``roadheader simulate`` and ``roadheader tune``: closed-loop scenarios over many seeds.

``simulate`` prints the metrics over the seeds (mean, standard deviation, worst), or with
``--json`` the runs and the summary (``api.sim_wire``), and draws one run with ``--plot``
(``api.plots``). ``tune`` searches the controller gains by simulation (``tuning.SCORE_HELP``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

from api.cli.common import (
    EXIT_CODES,
    CliError,
    add_time_budget,
    build_solvers,
    deadline_of,
    planner_errors,
    progress,
    seed_range,
    within,
)
from api.cli.sweep import add_sweep_options, sweep_of
from api.deadline import Deadline
from api.sim_wire import simulation_json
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
from planner.sim.sweeps import RunMap, serial_map
from planner.sim.tuning import Trial

MAX_SIM_STEPS = 500
"""Longest run ``--steps`` accepts [steps]."""


def scenario_config(name: str, steps: int | None = None) -> SimulationConfig:
    """The named scenario (``--steps`` overriding its run length); unknown names are CliError."""
    if name not in SCENARIOS:
        raise CliError(f"unknown scenario {name!r}; one of: {', '.join(sorted(SCENARIOS))}")
    if steps is not None and not 1 <= steps <= MAX_SIM_STEPS:
        raise CliError(f"--steps: must be in [1, {MAX_SIM_STEPS}], got {steps}")
    with planner_errors():
        return scenario(name) if steps is None else scenario(name, steps=steps)


# --- simulate ----------------------------------------------------------------------------------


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
        with progress(len(seeds), f"simulate {name}", quiet) as bar, planner_errors():

            def done(_: SimulationResult) -> None:
                deadline.checkpoint()
                bar.update()

            return run_seeds(config, seeds, on_result=done)

    return config, within(deadline, "the simulation", work)


def cmd_simulate(args: argparse.Namespace) -> int:
    seeds = seed_range(args.first_seed, args.seeds)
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
    map_runs: RunMap = serial_map,
) -> list[Trial]:
    """The gain search of planner.sim.tuning with a progress bar and CLI error mapping, within the
    deadline (none: wait), its runs through ``map_runs`` (default: in this process)."""
    deadline = deadline or Deadline(None)
    build_solvers(deadline, [config.request.limits.max_steps])

    def work() -> list[Trial]:
        with planner_errors(), progress(trials * len(seeds), "tune", quiet) as bar:

            def done() -> None:
                deadline.checkpoint()
                bar.update()

            return tuning.tune(config, seeds, trials, seed, done, map_runs)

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


def cmd_tune(args: argparse.Namespace) -> int:
    if args.trials < 1:
        raise CliError(f"--trials: must be at least 1, got {args.trials}")
    seeds = seed_range(0, args.seeds)
    deadline = deadline_of(args)
    config = scenario_config(args.scenario)
    with sweep_of(args) as map_runs:
        trials = tune(config, seeds, args.trials, args.seed, deadline=deadline, map_runs=map_runs)
    print(format_trials(args.scenario, seeds, trials, args.seed))
    return 0


# --- the parsers -------------------------------------------------------------------------------


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``roadheader simulate`` and ``roadheader tune`` and their options."""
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
    add_time_budget(sim, "all the runs")
    sim.set_defaults(func=cmd_simulate)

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
    add_time_budget(tn, "the whole search")
    add_sweep_options(tn)
    tn.set_defaults(func=cmd_tune)
