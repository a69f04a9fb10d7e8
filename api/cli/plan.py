"""``roadheader plan``: one plan from ``--start`` and a ``--config`` request body (JSON or TOML),
with ``--roadway`` (a roadway with bends) and ``--keep-out`` (zones) in place of the body's, as a
table of steps and metrics or, with ``--json``, exactly as ``POST /v1/plans`` answers."""

from __future__ import annotations

import argparse
import json
import tomllib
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
from api.problems import field_errors
from api.schemas import PlanOut, PlanRequestModel, plan_id_for, plan_out, plan_request_to_planner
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


def _load_file(option: str, path: str) -> Any:
    """The data of a JSON file, or of a TOML file (by its ``.toml`` suffix)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{option}: cannot read {path}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise CliError(f"{option}: {path} is not UTF-8 text: {exc.reason}") from exc
    if Path(path).suffix.lower() == ".toml":
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CliError(f"{option}: {path}: TOML syntax error: {exc}") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliError(f"{option}: {path} line {exc.lineno}: {exc.msg}") from exc


def _load_config(path: str | None) -> dict[str, Any]:
    if path is None:
        return {}
    data = _load_file("--config", path)
    if not isinstance(data, dict):
        raise CliError(f"--config: {path} must hold an object (a POST /v1/plans body)")
    return data


def _load_roadway(path: str) -> dict[str, Any]:
    """A roadway object: the file's top level, or its ``roadway`` table."""
    data = _load_file("--roadway", path)
    if isinstance(data, dict) and set(data) == {"roadway"}:
        data = data["roadway"]
    if not isinstance(data, dict):
        raise CliError(
            f'--roadway: {path} must hold a roadway object ({{"centre_line": ..., '
            '"width_m": ...} or a [roadway] table)'
        )
    return data


def _load_keep_out(path: str) -> list[Any]:
    """Keep-out zones: a list of ``{"name", "polygon"}``, an object (or TOML file) with a
    ``keep_out`` list, or a GeoJSON FeatureCollection of Polygons named by ``properties.name``."""
    data = _load_file("--keep-out", path)
    if isinstance(data, dict) and data.get("type") == "FeatureCollection":
        features = data.get("features")
        if not isinstance(features, list):
            raise CliError(f"--keep-out: {path}: a FeatureCollection needs a features list")
        zones = []
        for i, feature in enumerate(features):
            props = feature.get("properties") if isinstance(feature, dict) else None
            name = props.get("name") if isinstance(props, dict) else None
            geometry = feature.get("geometry") if isinstance(feature, dict) else None
            zones.append({"name": name if name is not None else f"zone {i}", "polygon": geometry})
        return zones
    if isinstance(data, dict) and set(data) == {"keep_out"}:
        data = data["keep_out"]
    if not isinstance(data, list):
        raise CliError(
            f"--keep-out: {path} must hold a list of zones, a keep_out list or a GeoJSON "
            "FeatureCollection"
        )
    return data


def _validation_message(exc: ValidationError) -> str:
    errors = field_errors(exc.errors(), model=PlanRequestModel)  # a typo gets a did-you-mean
    return "invalid request: " + "; ".join(f"{e.field}: {e.message}" for e in errors)


def build_request(
    start: str | None,
    config: str | None,
    roadway: str | None = None,
    keep_out: str | None = None,
) -> PlanRequestModel:
    """The plan request from ``--config``, with ``--roadway`` and ``--keep-out`` in place of its
    roadway and zones and ``--start`` overriding its start."""
    body = _load_config(config)
    if roadway is not None:
        body["roadway"] = _load_roadway(roadway)
    if keep_out is not None:
        body["keep_out"] = _load_keep_out(keep_out)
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
        result = plan_with(plan_request_to_planner(body), planner)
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
        f"{'heading [deg]':>13} {'bearing [deg]':>13} {'wL [rpm]':>9} {'wR [rpm]':>9}"
    )
    rows = [head, "-" * len(head)]
    for s in out.steps:
        rows.append(
            f"{s.index:>4} {s.section:<10} {s.v_m_per_step:>7.3f} {s.turn_deg_per_step:>10.3f} "
            f"{s.pose.x_m:>8.3f} {s.pose.y_m:>8.3f} {s.pose.heading_deg:>13.3f} "
            f"{s.pose.bearing_deg:>13.3f} "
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
    if m.keep_out_clearance_m is not None:
        rows.append(f"keep-out clearance      {m.keep_out_clearance_m:.3f} m")
    return "\n".join(rows)


# --- the command -------------------------------------------------------------------------------


def cmd_plan(args: argparse.Namespace) -> int:
    request = build_request(args.start, args.config, args.roadway, args.keep_out)
    body = with_quality(request, args.quality)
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
    p.add_argument(
        "--start",
        metavar="X_M,Y_M,HEADING_DEG",
        help="start pose of the reference point in the mine frame [m,m,deg]; a negative first "
        "number needs '=': --start=-1.0,0,90 (default: the --config body's start)",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="JSON (or .toml) file with a POST /v1/plans body (default: none, the body's "
        "defaults of docs/api.md)",
    )
    p.add_argument(
        "--roadway",
        metavar="FILE",
        help="JSON or .toml file with the roadway (e.g. a centre_line of line and arc elements), "
        "in place of the --config body's (default: the body's roadway, else the straight one)",
    )
    p.add_argument(
        "--keep-out",
        metavar="FILE",
        help="JSON or .toml file with keep-out zones (a list of {name, polygon}, a keep_out "
        "list, or a GeoJSON FeatureCollection), in place of the --config body's (default: the "
        "body's zones, else none)",
    )
    p.add_argument(
        "--json", action="store_true", help="print the POST /v1/plans answer, not the table"
    )
    p.add_argument(
        "--planner",
        default="optimal",
        choices=PLANNER_NAMES,
        help="optimal: the NLP's plan; arc, pure_pursuit: the baselines",
    )
    p.add_argument("--quality", choices=QUALITY_CHOICES, help=QUALITY_HELP)
    add_time_budget(p, "the plan")
    p.set_defaults(func=cmd_plan)
