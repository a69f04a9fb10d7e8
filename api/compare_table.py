"""The comparison table: one line per variant, from the answer's row and the variant's runs.

The table is computed from the wire row (``CompareRowOut``), so the service's answer and the
command's table hold the same numbers: ``table_row(row)`` turns a row of ``POST
/v1/plans/compare`` into the table's line. The numbers come from the planner
(``planner.sim.comparison``); this module names the columns and prints them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from api.schemas import CompareRowOut
from planner.sim.comparison import closed_loop_summary, wheel_speed_metrics
from planner.sim.simulation import SimulationResult


@dataclass(frozen=True)
class TableRow:
    """One variant's line of the comparison table (``None``: no plan, or not simulated)."""

    name: str
    planner: str
    transition_steps: int | None
    head_crossed_centre_line: bool | None
    swept_area_m2: float | None
    derived_area_m2: float | None
    overcut_left_m2: float | None
    overcut_right_m2: float | None
    max_wheel_speed_change_rpm: float | None
    """Largest change of either track's wheel speed from one step to the next, over the whole
    plan (mechanical wear) [rpm]."""
    mean_track_speed_difference_rpm: float | None
    """Mean of |left - right| wheel speed over the transition steps: the skid steering that
    turns the machine, a proxy for track slip and drive power [rpm]."""
    keep_out_clearance_m: float | None
    """Least distance of the swept region to a keep-out zone (0: it touches one); None without
    zones, or without a plan [m]."""
    seeds: int
    """Closed-loop runs (0: not simulated)."""
    converged_runs: int
    converged_step_mean: float | None
    """Mean converged step over the runs that converged [step]."""
    converged_step_worst: int | None
    """Latest converged step over the seeds; None when a run never converged [step]."""
    residual_lateral_mean_m: float | None
    """Mean over the seeds of a run's mean |offset from the centre line| over its last 5 steps."""
    residual_lateral_worst_m: float | None
    derived_area_closed_loop_mean_m2: float | None
    """Mean over the seeds of the derived area of the path really driven, slip and all [m^2]."""
    error: dict[str, Any] | None = None
    """Why the variant has no plan: the problem's type, title, status, detail (and blocking)."""
    simulation_error: str | None = None

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


TABLE_COLUMNS = tuple(f.name for f in TableRow.__dataclass_fields__.values())
"""Keys of a table row, in order (the CSV header)."""
_PLAN_COLUMNS = TABLE_COLUMNS[2 : TABLE_COLUMNS.index("seeds")]  # from the plan alone


def _problem_json(compare_row: CompareRowOut) -> dict[str, Any] | None:
    """The row's problem without its request's own members; null members left out (a null
    inside one, a relaxation's ``feasible_from``, stays)."""
    if compare_row.error is None:
        return None
    data = compare_row.error.model_dump(mode="json", exclude={"instance", "request_id"})
    return {k: v for k, v in data.items() if v is not None}


def table_row(
    compare_row: CompareRowOut,
    runs: Sequence[SimulationResult] = (),
    simulation_error: str | None = None,
) -> TableRow:
    """The table line of an answer's row and the variant's closed-loop runs."""
    plan = compare_row.plan
    plan_columns: dict[str, Any] = dict.fromkeys(_PLAN_COLUMNS)
    if plan is not None:
        m = plan.metrics
        wheels = wheel_speed_metrics(
            [s.wheel_speeds.left_rpm for s in plan.steps],
            [s.wheel_speeds.right_rpm for s in plan.steps],
            m.transition_steps,
        )
        plan_columns = {
            "transition_steps": m.transition_steps,
            "head_crossed_centre_line": m.head_crossed_centre_line,
            "swept_area_m2": m.swept_area_m2,
            "derived_area_m2": m.derived_area_m2,
            "overcut_left_m2": m.overcut_left_m2,
            "overcut_right_m2": m.overcut_right_m2,
            "max_wheel_speed_change_rpm": wheels.max_change_rpm,
            "mean_track_speed_difference_rpm": wheels.mean_track_difference_rpm,
            "keep_out_clearance_m": m.keep_out_clearance_m,
        }
    loop = closed_loop_summary(runs)
    return TableRow(
        name=compare_row.name,
        planner=compare_row.planner,
        **plan_columns,
        seeds=loop.seeds,
        converged_runs=loop.converged_runs,
        converged_step_mean=loop.converged_step_mean,
        converged_step_worst=loop.converged_step_worst,
        residual_lateral_mean_m=loop.residual_lateral_mean_m,
        residual_lateral_worst_m=loop.residual_lateral_worst_m,
        derived_area_closed_loop_mean_m2=loop.derived_area_mean_m2,
        error=_problem_json(compare_row),
        simulation_error=simulation_error,
    )


# --- the printed table -------------------------------------------------------------------------


def problem_kind(error: dict[str, Any]) -> str:
    """The last part of a row's problem type: ``plan-infeasible``, ``solver-failed``."""
    return str(error.get("type", "")).rsplit("/", 1)[-1]


def _num(x: float | None, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if x is None else f"{x:>{width}.{digits}f}"


def yes_no(x: bool | None) -> str:
    """A switch in a table: yes, no, or - when it does not apply."""
    return "-" if x is None else "yes" if x else "no"


def format_table(rows: Sequence[TableRow]) -> str:
    """The comparison as a readable text table, with a note per variant without a plan."""
    name_w = max(12, *(len(r.name) for r in rows))
    head = (
        f"{'variant':<{name_w}} {'planner':<12} {'steps':>5} {'head':>5} {'swept':>7} "
        f"{'derived':>7} {'left':>6} {'right':>6} {'max dw':>7} {'|wL-wR|':>7} {'keep':>5} | "
        f"{'conv':>5} "
        f"{'conv step':>11} {'resid lat [m]':>13} {'derived':>7}"
    )
    units = (
        f"{'':<{name_w}} {'':<12} {'':>5} {'cross':>5} {'[m^2]':>7} {'[m^2]':>7} {'[m^2]':>6} "
        f"{'[m^2]':>6} "
        f"{'[rpm]':>7} {'[rpm]':>7} {'out':>5} | {'runs':>5} {'mean':>5} {'worst':>5} {'mean':>6} "
        f"{'worst':>6} {'[m^2]':>7}"
    )
    lines = [head, units, "-" * len(head)]
    notes = []
    for r in rows:
        runs = f"{r.converged_runs}/{r.seeds}" if r.seeds else "-"
        steps = "-" if r.transition_steps is None else str(r.transition_steps)
        worst = r.converged_step_worst
        conv_worst = "-" if not r.seeds else "never" if worst is None else str(worst)
        lines.append(
            f"{r.name:<{name_w}} {r.planner:<12} {steps:>5} "
            f"{yes_no(r.head_crossed_centre_line):>5} {_num(r.swept_area_m2, 7, 2)} "
            f"{_num(r.derived_area_m2, 7, 3)} {_num(r.overcut_left_m2, 6, 3)} "
            f"{_num(r.overcut_right_m2, 6, 3)} {_num(r.max_wheel_speed_change_rpm, 7, 4)} "
            f"{_num(r.mean_track_speed_difference_rpm, 7, 4)} "
            f"{_num(r.keep_out_clearance_m, 5, 2)} | {runs:>5} "
            f"{_num(r.converged_step_mean, 5, 1)} {conv_worst:>5} "
            f"{_num(r.residual_lateral_mean_m, 6, 3)} {_num(r.residual_lateral_worst_m, 6, 3)} "
            f"{_num(r.derived_area_closed_loop_mean_m2, 7, 3)}"
        )
        if r.error is not None:
            notes.append(
                f"{r.name}: no plan ({problem_kind(r.error)}): {r.error.get('detail', '')}"
            )
        if r.simulation_error is not None:
            notes.append(f"{r.name}: simulation failed: {r.simulation_error}")
    lines += [
        "",
        "Left of |: the plan. head cross: the cutting head crosses the centre line; swept,",
        "derived, left, right: excavated areas (transition and follow-on); max dw: largest",
        "wheel-speed change between steps; |wL-wR|: mean difference between the tracks over the",
        "transition; keep out: least distance of the cut to a keep-out zone [m] (- without",
        "zones). Right of |: the closed loop over the seeds (slip, UWB noise, SVD-UKF):",
        "converged runs, converged step, residual lateral error, and the derived area of the",
        "path really driven.",
    ]
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)
