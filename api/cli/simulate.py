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
from api.schemas.tracker import controller_model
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
    map_runs: RunMap = serial_map,
) -> tuple[SimulationConfig, list[SimulationResult]]:
    """Run scenario ``name`` once per seed, with a progress bar unless ``quiet``, within the
    deadline (none: wait), its runs through ``map_runs`` (default: in this process)."""
    config = scenario_config(name, steps)
    deadline = deadline or Deadline(None)
    build_solvers(deadline, [config.request.limits.max_steps])

    def work() -> list[SimulationResult]:
        with progress(len(seeds), f"simulate {name}", quiet) as bar, planner_errors():

            def done(_: SimulationResult) -> None:
                deadline.checkpoint()
                bar.update()

            return run_seeds(config, seeds, on_result=done, map_runs=map_runs)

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
    with sweep_of(args) as map_runs:
        config, results = run_simulation(
            args.scenario, seeds, args.steps, args.json, deadline, map_runs
        )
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
        f"{'rank':>4} {'trial':>5} {'k1':>6} {'k2':>6} {'k_lat':>6} {'eps1 [m]':>8} "
        f"{'eps2 [deg]':>10} {'lateral [m]':>11} {'along [m]':>10} {'converged':>9} "
        f"{'score [m]':>10}"
    )

    def row(rank: str, t: Trial) -> str:
        g = controller_model(t.gains)  # the table is in the units of the wire, as the JSON is
        return (
            f"{rank:>4} {t.index:>5} {g.k1_per_step:>6.3f} {g.k2_per_step:>6.3f} "
            f"{g.k_lateral_per_m:>6.3f} {g.eps1_m_per_step:>8.4f} {g.eps2_deg_per_step:>10.4f} "
            f"{t.lateral_m:>11.4f} {t.along_m:>10.4f} {t.converged_share:>9.2f} {t.score:>10.4f}"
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
    rows += [
        f"best score     {best.score:.6f} m (trial {best.index})",
        f"default score  {default.score:.6f} m (trial 0)",
        f"best gains     {best_gains_json(best)}",
        f"               ({GAINS_HELP})",
    ]
    return "\n".join(rows)


GAINS_HELP = (
    'the "controller" object of POST /v1/sessions and POST /v1/simulations, in its units: '
    "paste it as it is"
)


def best_gains_json(best: Trial) -> str:
    """The gains of ``best`` as the wire's ``controller`` object (``tune``'s last lines)."""
    return json.dumps(controller_model(best.gains).model_dump())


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


_WIRE_GAINS = {  # GAIN_BOUNDS' names on the wire (ControllerModel), and whether in degrees
    "k1": ("k1_per_step", False),
    "k2": ("k2_per_step", False),
    "k_lateral": ("k_lateral_per_m", False),
    "eps1": ("eps1_m_per_step", False),
    "eps2": ("eps2_deg_per_step", True),
}


def _search_box() -> str:
    """``tuning.GAIN_BOUNDS`` in the wire's names and units, for tune's help."""
    parts = []
    for name, (lo, hi) in tuning.GAIN_BOUNDS.items():
        wire, degrees = _WIRE_GAINS[name]
        lo, hi = (math.degrees(lo), math.degrees(hi)) if degrees else (lo, hi)
        parts.append(f"{wire} in [{lo:.3g}, {hi:.3g}]")
    return ", ".join(parts)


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
    sim.add_argument(
        "--seeds", type=int, default=20, metavar="N", help="closed-loop runs, one per seed [count]"
    )
    sim.add_argument(
        "--first-seed",
        type=int,
        default=0,
        metavar="S",
        help="first seed: the runs use seeds S..S+N-1 [integer]",
    )
    sim.add_argument(
        "--steps",
        type=int,
        metavar="K",
        help=f"run length [steps], 1..{MAX_SIM_STEPS} (default: the scenario's, 30 or 45)",
    )
    sim.add_argument(
        "--plot",
        metavar="FILE",
        help="draw the first seed's run (.png, .svg, ... by extension) (default: none, no plot)",
    )
    sim.add_argument(
        "--json", action="store_true", help="print the runs and the summary as JSON, not the table"
    )
    add_time_budget(sim, "all the runs")
    add_sweep_options(sim)
    sim.set_defaults(func=cmd_simulate)

    tn = sub.add_parser(
        "tune",
        help="search the controller gains by simulation",
        description=(
            f"Random search over the controller gains ({_search_box()}): the default gains are "
            "the first candidate, the rest are drawn uniformly with --seed, so a run is "
            "reproducible. Every candidate runs the scenario on seeds 0..N-1 from one shared "
            f"initial plan. {tuning.SCORE_HELP}. Prints the top 5 candidates, the default's "
            f"score and the best gains as {GAINS_HELP}."
        ),
        epilog=EXIT_CODES,
    )
    tn.add_argument(
        "--scenario",
        default="traj1-noisy-svdukf",
        metavar="NAME",
        help=f"one of: {names}",
    )
    tn.add_argument(
        "--seeds", type=int, default=20, metavar="N", help="closed-loop runs per candidate [count]"
    )
    tn.add_argument(
        "--trials",
        type=int,
        default=30,
        metavar="T",
        help="candidates, the default gains included [count]",
    )
    tn.add_argument(
        "--seed", type=int, default=0, metavar="S", help="seed of the random search [integer]"
    )
    add_time_budget(tn, "the whole search")
    add_sweep_options(tn)
    tn.set_defaults(func=cmd_tune)
