"""Comparison of plan variants: the one implementation behind ``POST /v1/plans/compare`` and
``roadheader compare``.

A comparison is a base plan request and variants; each variant names a planner ("optimal" or a
baseline) and the parts of the request it overrides, deep-merged onto the base
(``schemas.merge_request``: one form of the roadway replaces the other; a variant's keep-out
zones replace the base's). The stages, where they live, and who uses them::

    scenario file (TOML)       --load_scenario------>  Scenario      compare_scenario   CLI
    CompareRequestModel        --variants----------->  [Variant]; errors variants.N.*   both
    Variant                    --plan_variant------->  Plan | PlannerError              CLI (*)
    Variant + PlanOut | error  --row---------------->  CompareRowOut (the HTTP row)     both
    Variant + Plan             --simulate_variant--->  [SimulationResult]  planner.sim  CLI
    CompareRowOut + runs       --table_row---------->  TableRow      compare_table      both

(*) The service runs the same ``plan_with`` in a worker process (``workers.plan_job``).

This module validates the variants and wires them to the planner: the closed loop and the
table's numbers are the planner's (``planner.sim.comparison``), the table's columns and text are
``api.compare_table``'s, the files ``api.report``'s. Errors::

    ComparisonError
    ├── InvalidComparison    bad variant overrides (the field errors, variants.N.<field>)
    └── ScenarioError        a scenario file that cannot be read or is not a valid comparison
                             (api.compare_scenario)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from pydantic import ValidationError

from api.compare_table import TableRow, table_row
from api.problem_hints import note_radians
from api.problems import field_errors, planner_problem
from api.schemas import (
    CompareRequestModel,
    CompareRowOut,
    FieldErrorOut,
    PlannerName,
    PlanOut,
    PlanRequestModel,
    merge_request,
    plan_id_for,
    plan_out,
    prefixed_errors,
    wire_field,
)
from planner.model.errors import InvalidGeometry, InvalidParameter, PlannerError
from planner.model.plan import Plan
from planner.model.problem import PlanRequest, Quality
from planner.planning.search import plan_with
from planner.sim.comparison import simulate_variant
from planner.sim.simulation import SimulationResult

# --- errors ------------------------------------------------------------------------------------


class ComparisonError(Exception):
    """Root of the comparison's own errors."""


class InvalidComparison(ComparisonError):
    """Variant overrides that do not make a valid plan request (``errors`` names the fields)."""

    def __init__(self, errors: list[FieldErrorOut]) -> None:
        super().__init__("; ".join(f"{e.field}: {e.message}" for e in errors))
        self.errors = errors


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
            merged = merge_request(base, variant.overrides())
            if "quality" not in body.base.model_fields_set and variant.quality is None:
                merged.pop("quality", None)  # unset: with_default_quality may fill it in
            model = PlanRequestModel.model_validate(merged)
            out.append(Variant(variant.name, variant.planner, model, model.to_planner()))
        except ValidationError as exc:
            errors += field_errors(exc.errors(), ("variants", i), PlanRequestModel)
        except (InvalidParameter, InvalidGeometry) as exc:
            errors.append(
                FieldErrorOut(
                    field=f"variants.{i}.{wire_field(exc.field)}",
                    message=exc.message,
                    type=type(exc).__name__,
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
        note_radians(outcome, "start", variant.body.start)
        problem = planner_problem(None, outcome)
        return CompareRowOut(
            name=variant.name, planner=variant.planner, metrics=None, plan=None, error=problem
        )
    return CompareRowOut(
        name=variant.name, planner=variant.planner, metrics=outcome.metrics, plan=outcome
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
            v = o.variant
            runs = simulate_variant(v.request, v.planner, o.plan, seeds, on_run)
        except PlannerError as exc:  # FilterDiverged, or a failed initial plan
            out.append(replace(o, simulation_error=f"{type(exc).__name__}: {exc}"))
        else:
            out.append(replace(o, runs=tuple(runs)))
    return out
