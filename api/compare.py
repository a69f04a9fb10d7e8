"""Comparison of plan variants: the one implementation behind ``POST /v1/plans/compare`` and
``roadheader compare``.

A comparison is a base plan request and variants; each variant names a planner ("optimal" or a
baseline) and the parts of the request it overrides, deep-merged onto the base
(``schemas.merge``). The stages, and who uses them::

    scenario file (TOML)       --load_scenario---->  Scenario                        CLI
    CompareRequestModel        --variants--------->  [Variant]; errors variants.N.*  both
    Variant                    --plan_variant----->  Plan | PlannerError             CLI (*)
    Variant + PlanOut | error  --row-------------->  CompareRowOut (the HTTP row)    both
    Variant + Plan             --simulate_variant->  [SimulationResult], one a seed  CLI
    CompareRowOut + runs       --table_row-------->  TableRow (printed, CSV, JSON)   both

(*) The service runs the same ``plan_with`` in a worker process (``workers.plan_job``).

The table is computed from the wire row (``CompareRowOut``), so the service's answer and the
command's table hold the same numbers. Errors::

    ComparisonError
    ├── InvalidComparison    bad variant overrides (the field errors, variants.N.<field>)
    └── ScenarioError        a scenario file that cannot be read or is not a valid comparison
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from api.problems import field_errors, planner_problem
from api.schemas import (
    CompareRequestModel,
    CompareRowOut,
    FieldErrorOut,
    PlannerName,
    PlanOut,
    PlanRequestModel,
    merge,
    plan_id_for,
    plan_out,
    prefixed_errors,
)
from planner.control.replanning import follow_on_steps_for
from planner.model.errors import InvalidGeometry, InvalidParameter, PlannerError
from planner.model.plan import Plan
from planner.model.problem import PlanRequest, Quality
from planner.planning.search import plan_with
from planner.sim.plant import NoiseModel
from planner.sim.scenarios import PAPER_FILTER
from planner.sim.simulation import (
    NOISY_BAND,
    SimulationConfig,
    SimulationResult,
    run_seeds,
    summarise,
    tracker_config,
)

# --- errors ------------------------------------------------------------------------------------


class ComparisonError(Exception):
    """Root of the comparison's own errors."""


class InvalidComparison(ComparisonError):
    """Variant overrides that do not make a valid plan request (``errors`` names the fields)."""

    def __init__(self, errors: list[FieldErrorOut]) -> None:
        super().__init__("; ".join(f"{e.field}: {e.message}" for e in errors))
        self.errors = errors


class ScenarioError(ComparisonError):
    """A scenario file that cannot be read or is not a valid comparison (the message says where)."""


# --- variants ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One validated variant: its wire request (base plus overrides) and the planner's request."""

    name: str
    planner: PlannerName
    body: PlanRequestModel
    request: PlanRequest

    @property
    def plan_id(self) -> str:
        return plan_id_for(self.body, self.planner)


def with_default_quality(variants: Sequence[Variant], quality: Quality) -> list[Variant]:
    """``variants`` with ``quality`` wherever their body (base and overrides) leaves it unset."""
    out = []
    for v in variants:
        if "quality" in v.body.model_fields_set:
            out.append(v)
            continue
        body = v.body.model_copy(update={"quality": quality})
        out.append(replace(v, body=body, request=replace(v.request, quality=quality)))
    return out


def variants(body: CompareRequestModel) -> list[Variant]:
    """Every variant of ``body``, its overrides deep-merged onto the base, validated.

    Raises
    ------
    PlannerError
        InvalidParameter or InvalidGeometry of the base, its field prefixed with ``base.``.
    InvalidComparison
        Every bad override and every repeated name, as ``variants.N.<field>`` (N from 0).
    """
    with prefixed_errors("base."):
        body.base.to_planner()
    base = body.base.model_dump()
    errors: list[FieldErrorOut] = []
    out: list[Variant] = []
    seen: set[str] = set()
    for i, variant in enumerate(body.variants):
        if variant.name in seen:
            errors.append(
                FieldErrorOut(
                    field=f"variants.{i}.name",
                    message=f"duplicate variant name {variant.name!r}",
                    type="duplicate",
                )
            )
        seen.add(variant.name)
        try:
            merged = merge(base, variant.overrides())
            if "quality" not in body.base.model_fields_set and variant.quality is None:
                merged.pop("quality", None)  # unset: with_default_quality may fill it in
            model = PlanRequestModel.model_validate(merged)
            out.append(Variant(variant.name, variant.planner, model, model.to_planner()))
        except ValidationError as exc:
            errors += field_errors(exc.errors(), ("variants", i))
        except (InvalidParameter, InvalidGeometry) as exc:
            errors.append(
                FieldErrorOut(
                    field=f"variants.{i}.{exc.field}", message=exc.message, type=type(exc).__name__
                )
            )
    if errors:
        raise InvalidComparison(errors)
    return out


def plan_variant(variant: Variant) -> Plan:
    """The variant's plan; raises the planner's PlanInfeasible or SolverFailed."""
    return plan_with(variant.request, variant.planner)


def row(variant: Variant, outcome: PlanOut | PlannerError) -> CompareRowOut:
    """The answer's row of a variant: its plan, or the problem that explains why it has none."""
    if isinstance(outcome, PlannerError):
        problem = planner_problem(None, outcome)
        return CompareRowOut(
            name=variant.name, planner=variant.planner, metrics=None, plan=None, error=problem
        )
    return CompareRowOut(
        name=variant.name, planner=variant.planner, metrics=outcome.metrics, plan=outcome
    )


# --- simulation --------------------------------------------------------------------------------

MIN_SIM_STEPS = 30
"""Shortest closed-loop run of a variant [steps] (the paper's trajectory 1 runs 30)."""
SETTLE_STEPS = 5
"""Steps a run lasts beyond the variant's step limit or transition, whichever is longer: one
residual window (the paper's trajectory 2, 40 steps allowed, runs 45)."""


def simulation_config(variant: Variant, plan: Plan) -> SimulationConfig:
    """The closed loop a variant is simulated in: the paper's slip and UWB noise, its SVD-UKF.

    The tracker plans again from the request, with its margins on the step and turn limits (and
    the full limits when the margins leave no plan), so an optimal variant's tracked plan may
    differ a little from its compared one.
    """
    n = max(variant.request.limits.max_steps, plan.metrics.transition_steps)
    # The tracker's plans and replans are online ones: quality "fast", whatever the variant's
    # (a "best" plan costs seconds, per seed and per replan); the table shows the variant's plan.
    return SimulationConfig(
        replace(variant.request, quality="fast"),
        filter=PAPER_FILTER,
        noise=NoiseModel(),
        band=NOISY_BAND,
        steps=max(MIN_SIM_STEPS, n + SETTLE_STEPS),
    )


def simulate_variant(
    variant: Variant,
    plan: Plan,
    seeds: Sequence[int],
    on_result: Callable[[SimulationResult], None] | None = None,
) -> list[SimulationResult]:
    """The variant tracked once per seed.

    An optimal variant runs as ``run_seeds`` runs a scenario: the tracker plans it again with
    its margins on the step and turn limits. A baseline's own plan is tracked (the tracker would
    plan optimally), planned under the same margins and with a follow-on that covers the run; a
    replan during the run, when the machine strays, is an optimal one.
    """
    config = simulation_config(variant, plan)
    if variant.planner == "optimal":
        return run_seeds(config, seeds, on_result)
    follow_on = follow_on_steps_for(config.steps)  # as the tracker's own plans
    margined = tracker_config(config).planning_request(variant.request.start.as_tuple(), follow_on)
    return run_seeds(config, seeds, on_result, plan_with(margined, variant.planner))


# --- the table ---------------------------------------------------------------------------------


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


def wheel_speed_metrics(
    left_rpm: Sequence[float], right_rpm: Sequence[float], transition_steps: int
) -> tuple[float, float]:
    """(max change between consecutive steps, mean |left - right| over the transition) [rpm].

    >>> wheel_speed_metrics([0.25, 0.5, 0.5], [0.0, 0.25, 0.5], 2)
    (0.25, 0.25)
    """
    changes = [abs(b - a) for w in (left_rpm, right_rpm) for a, b in pairwise(w)]
    diffs = [abs(a - b) for a, b in zip(left_rpm[:transition_steps], right_rpm, strict=False)]
    max_change = max(changes, default=0.0)
    mean_diff = sum(diffs) / len(diffs) if diffs else 0.0
    return max_change, mean_diff


def _problem_json(compare_row: CompareRowOut) -> dict[str, Any] | None:
    """The row's problem without its request's own members; null members left out (a null
    inside one, a relaxation's ``feasible_from``, stays)."""
    if compare_row.error is None:
        return None
    data = compare_row.error.model_dump(mode="json", exclude={"instance", "request_id"})
    return {k: v for k, v in data.items() if v is not None}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def table_row(
    compare_row: CompareRowOut,
    runs: Sequence[SimulationResult] = (),
    simulation_error: str | None = None,
) -> TableRow:
    """The table line of an answer's row and the variant's closed-loop runs."""
    plan = compare_row.plan
    sim: dict[str, Any] = {
        "seeds": len(runs),
        "converged_runs": 0,
        "converged_step_mean": None,
        "converged_step_worst": None,
        "residual_lateral_mean_m": None,
        "residual_lateral_worst_m": None,
        "derived_area_closed_loop_mean_m2": None,
    }
    if runs:
        s = summarise([r.metrics for r in runs])
        conv, lat = s["converged_step"], s["residual_lateral_m"]
        sim.update(
            converged_runs=conv.count,
            converged_step_mean=_finite(conv.mean),
            converged_step_worst=int(conv.worst) if conv.count == len(runs) else None,
            residual_lateral_mean_m=lat.mean,
            residual_lateral_worst_m=lat.worst,
            derived_area_closed_loop_mean_m2=s["derived_area_m2"].mean,
        )
    plan_columns: dict[str, Any] = dict.fromkeys(_PLAN_COLUMNS)
    if plan is not None:
        m = plan.metrics
        max_change, mean_diff = wheel_speed_metrics(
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
            "max_wheel_speed_change_rpm": max_change,
            "mean_track_speed_difference_rpm": mean_diff,
        }
    return TableRow(
        name=compare_row.name,
        planner=compare_row.planner,
        **plan_columns,
        **sim,
        error=_problem_json(compare_row),
        simulation_error=simulation_error,
    )


# --- a whole comparison, in process (the CLI) --------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """A variant, its plan (or the row's error), and its closed-loop runs."""

    variant: Variant
    row: CompareRowOut
    plan: Plan | None
    runs: tuple[SimulationResult, ...] = ()
    simulation_error: str | None = None

    @property
    def table(self) -> TableRow:
        return table_row(self.row, self.runs, self.simulation_error)


def plan_variants(
    to_plan: Sequence[Variant], on_plan: Callable[[Variant], None] | None = None
) -> list[Outcome]:
    """Plan every variant in this process; an infeasible one gets its error row."""
    out = []
    for variant in to_plan:
        try:
            plan = plan_variant(variant)
        except PlannerError as exc:  # as the service's worker answers it: the row's error
            out.append(Outcome(variant, row(variant, exc), None))
        else:
            out.append(Outcome(variant, row(variant, plan_out(plan, variant.plan_id)), plan))
        if on_plan is not None:
            on_plan(variant)
    return out


def simulate_outcomes(
    outcomes: Sequence[Outcome],
    seeds: Sequence[int],
    on_run: Callable[[SimulationResult], None] | None = None,
) -> list[Outcome]:
    """Every planned variant tracked once per seed; a failed simulation is noted on its row."""
    out = []
    for o in outcomes:
        if o.plan is None or not seeds:
            out.append(o)
            continue
        try:
            runs = simulate_variant(o.variant, o.plan, seeds, on_run)
        except PlannerError as exc:  # FilterDiverged, or a failed initial plan
            out.append(replace(o, simulation_error=f"{type(exc).__name__}: {exc}"))
        else:
            out.append(replace(o, runs=tuple(runs)))
    return out


# --- scenario files ----------------------------------------------------------------------------

SCENARIO_KEYS = ("title", "description", "seeds", "base", "variants")
"""Top-level keys a scenario file may have."""
MAX_SEEDS = 1000
"""Most closed-loop runs per variant a scenario (or ``--seeds``) may ask for."""


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario file."""

    title: str
    description: str
    seeds: int | None
    """Default number of closed-loop runs per variant (``--seeds`` overrides it)."""
    body: CompareRequestModel
    """What ``POST /v1/plans/compare`` would be sent."""
    variants: tuple[Variant, ...]
    source: str
    """The file's name, for messages and the report."""
    text: str
    """The file's text, for the report."""


def _section_lines(text: str) -> tuple[int | None, list[int]]:
    """Line numbers (1-based) of the ``[base]`` table and of every ``[[variants]]`` header."""
    base: int | None = None
    headers: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        key = line.split("#", 1)[0].strip().replace(" ", "")
        if key == "[[variants]]":
            headers.append(number)
        elif key.startswith("[base") and base is None:
            base = number
    return base, headers


def _located(source: str, text: str, errors: Sequence[FieldErrorOut]) -> str:
    """``source:LINE: field: message`` per error (the line when the field's table is found)."""
    base_line, variant_lines = _section_lines(text)
    out = []
    for e in errors:
        parts = e.field.split(".")
        line: int | None = None
        if parts[0] == "base":
            line = base_line
        elif parts[0] == "variants" and len(parts) > 1 and parts[1].isdigit():
            i = int(parts[1])
            line = variant_lines[i] if i < len(variant_lines) else None
        where = f"{source}:{line}" if line is not None else source
        out.append(f"{where}: {e.field}: {e.message}")
    return "\n".join(out)


def parse_scenario(text: str, source: str = "scenario") -> Scenario:
    """Parse and validate a scenario file's text (TOML; see docs/comparing-trajectories.md).

    Raises ScenarioError naming the line and column of a TOML syntax error, or the line (of the
    variant's ``[[variants]]`` header) and the field path of an invalid value.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: TOML syntax error: {exc}") from exc
    unknown = sorted(set(data) - set(SCENARIO_KEYS))
    if unknown:
        raise ScenarioError(
            f"{source}: unknown top-level key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(SCENARIO_KEYS)}"
        )
    title = data.get("title", Path(source).stem)
    description = data.get("description", "")
    seeds = data.get("seeds")
    if not isinstance(title, str) or not isinstance(description, str):
        raise ScenarioError(f"{source}: title and description must be strings")
    if seeds is not None and (
        isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS
    ):
        raise ScenarioError(f"{source}: seeds: must be an integer in [1, {MAX_SEEDS}]")
    if "base" not in data:
        raise ScenarioError(f"{source}: base: missing (a [base] table: a POST /v1/plans body)")
    if not data.get("variants"):
        raise ScenarioError(f"{source}: variants: none (add at least one [[variants]] table)")
    try:
        body = CompareRequestModel.model_validate(
            {"base": data["base"], "variants": data["variants"]}
        )
        found = variants(body)
    except ValidationError as exc:
        raise ScenarioError(_located(source, text, field_errors(exc.errors()))) from exc
    except InvalidComparison as exc:
        raise ScenarioError(_located(source, text, exc.errors)) from exc
    except (InvalidParameter, InvalidGeometry) as exc:  # the base's, already prefixed
        err = FieldErrorOut(field=exc.field, message=exc.message, type=type(exc).__name__)
        raise ScenarioError(_located(source, text, [err])) from exc
    return Scenario(title, description, seeds, body, tuple(found), source, text)


def load_scenario(path: str | Path) -> Scenario:
    """Read and parse a scenario file; ScenarioError when it cannot be read or is invalid."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read {p}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not UTF-8 text: {exc.reason}") from exc
    return parse_scenario(text, str(p))


# --- the printed table -------------------------------------------------------------------------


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
        f"{'derived':>7} {'left':>6} {'right':>6} {'max dw':>7} {'|wL-wR|':>7} | {'conv':>5} "
        f"{'conv step':>11} {'resid lat [m]':>13} {'derived':>7}"
    )
    units = (
        f"{'':<{name_w}} {'':<12} {'':>5} {'cross':>5} {'[m^2]':>7} {'[m^2]':>7} {'[m^2]':>6} "
        f"{'[m^2]':>6} "
        f"{'[rpm]':>7} {'[rpm]':>7} | {'runs':>5} {'mean':>5} {'worst':>5} {'mean':>6} "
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
            f"{_num(r.mean_track_speed_difference_rpm, 7, 4)} | {runs:>5} "
            f"{_num(r.converged_step_mean, 5, 1)} {conv_worst:>5} "
            f"{_num(r.residual_lateral_mean_m, 6, 3)} {_num(r.residual_lateral_worst_m, 6, 3)} "
            f"{_num(r.derived_area_closed_loop_mean_m2, 7, 3)}"
        )
        if r.error is not None:
            kind = str(r.error.get("type", "")).rsplit("/", 1)[-1]
            notes.append(f"{r.name}: no plan ({kind}): {r.error.get('detail', '')}")
        if r.simulation_error is not None:
            notes.append(f"{r.name}: simulation failed: {r.simulation_error}")
    lines += [
        "",
        "Left of |: the plan. head cross: the cutting head crosses the centre line; swept,",
        "derived, left, right: excavated areas (transition and follow-on); max dw: largest",
        "wheel-speed change between steps; |wL-wR|: mean difference between the tracks over the",
        "transition. Right of |: the closed loop over the seeds (slip, UWB noise, SVD-UKF):",
        "converged runs, converged step, residual lateral error, and the derived area of the",
        "path really driven.",
    ]
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)
