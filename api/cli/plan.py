"""``roadheader plan``: one plan from ``--start`` and a ``--config`` request body, as a table of
steps and metrics or, with ``--json``, exactly as ``POST /v1/plans`` answers."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from api.cli.common import (
    EXIT_CODES,
    EXIT_INFEASIBLE,
    EXIT_SOLVER,
    CliError,
    add_time_budget,
    build_solvers,
    deadline_of,
    within,
)
from api.schemas import PlanOut, PlanRequestModel, plan_id_for, plan_out
from planner.model.errors import InvalidGeometry, InvalidParameter, PlanInfeasible, SolverFailed
from planner.model.problem import Quality
from planner.planning.search import PLANNER_NAMES, plan_with

QUALITY_CHOICES = ("fast", "best")
QUALITY_HELP = (
    "best (default): refine the NLP's plan on the exact derived area, never worse, seconds; "
    "fast: the NLP's plan alone (tens of ms, the HTTP default). Overrides the --config body's "
    "quality."
)

# --- the request -------------------------------------------------------------------------------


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


def with_quality(body: PlanRequestModel, quality: Quality | None) -> PlanRequestModel:
    """``body`` with ``--quality`` applied: the flag wins, then the body's own field, then
    "best" (the CLI's default; the HTTP default is "fast", docs/api.md)."""
    if quality is None and "quality" in body.model_fields_set:
        return body
    return body.model_copy(update={"quality": quality or "best"})


# --- the plan ----------------------------------------------------------------------------------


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


# --- the command -------------------------------------------------------------------------------


def cmd_plan(args: argparse.Namespace) -> int:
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


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``roadheader plan`` and its options."""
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
    add_time_budget(p, "the plan")
    p.set_defaults(func=cmd_plan)
