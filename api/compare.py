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
    Variant + Plan             --variant_runs------->  [SeedRun]           planner.sim  CLI
    SeedRun                    --run_or_error------->  SimulationResult | "Kind: msg"   CLI
    CompareRowOut + runs       --table_row---------->  TableRow      compare_table      both

(*) The service runs the same ``plan_with`` in a worker process (``jobs.plan_job``), or on its
Dask cluster (``api.sweeps.ServiceCluster``). The CLI plans every variant, then runs every
variant's seeds as one batch, each through a ``RunMap`` (``planner.sim.sweeps``): in this
process by default, on a Dask cluster with ``--scheduler``/``--workers`` (``api.sweeps``).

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
from api.jobs import FailedJob, call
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
    plan_request_to_planner,
    prefixed_errors,
    wire_field,
)
from planner.model.errors import InvalidGeometry, InvalidParameter, PlannerError
from planner.model.plan import Plan
from planner.model.problem import PlanRequest, Quality
from planner.planning.search import plan_with
from planner.sim.comparison import run_or_error, variant_runs
from planner.sim.simulation import SeedRun, SimulationResult
from planner.sim.sweeps import RunMap, serial_map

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
        plan_request_to_planner(body.base)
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
            out.append(
                Variant(variant.name, variant.planner, model, plan_request_to_planner(model))
            )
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


# --- a whole comparison (the CLI): in process, or through a sweep's RunMap ----------------------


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


def _plan_or_failure(variant: Variant) -> Plan | FailedJob:
    """The variant's plan, or its planner error in a form that pickles (a sweep maps this)."""
    return call(plan_variant, variant)


def plan_variants(
    to_plan: Sequence[Variant],
    on_plan: Callable[[Plan | FailedJob], None] | None = None,
    map_runs: RunMap = serial_map,
) -> list[Outcome]:
    """Plan every variant through ``map_runs`` (in this process, in order, by default); an
    infeasible one gets its error row. ``on_plan`` after each variant (progress)."""
    plans = map_runs(_plan_or_failure, to_plan, on_plan)
    out = []
    for variant, plan in zip(to_plan, plans, strict=True):
        if isinstance(plan, FailedJob):  # as the service's worker answers it: the row's error
            out.append(Outcome(variant, row(variant, plan.rebuild()), None))
        else:
            out.append(Outcome(variant, row(variant, plan_out(plan, variant.plan_id)), plan))
    return out


def simulate_outcomes(
    outcomes: Sequence[Outcome],
    seeds: Sequence[int],
    on_run: Callable[[SimulationResult | str], None] | None = None,
    map_runs: RunMap = serial_map,
) -> list[Outcome]:
    """Every planned variant tracked once per seed, all variants' runs as one batch through
    ``map_runs`` (in this process, in order, by default); a failed simulation is noted on its
    row (the first failing seed's error)."""
    runs: list[SeedRun] = []
    spans: list[tuple[int, int] | str | None] = []  # a variant's runs, its error, or no runs
    for o in outcomes:
        if o.plan is None or not seeds:
            spans.append(None)
            continue
        try:
            mine = variant_runs(o.variant.request, o.variant.planner, o.plan, seeds)
        except PlannerError as exc:  # the tracked plan failed
            spans.append(f"{type(exc).__name__}: {exc}")
            continue
        spans.append((len(runs), len(runs) + len(mine)))
        runs += mine
    results = map_runs(run_or_error, runs, on_run)
    out = []
    for o, span in zip(outcomes, spans, strict=True):
        if span is None:
            out.append(o)
        elif isinstance(span, str):
            out.append(replace(o, simulation_error=span))
        else:
            mine_results = results[span[0] : span[1]]
            errors = [r for r in mine_results if isinstance(r, str)]
            if errors:
                out.append(replace(o, simulation_error=errors[0]))
            else:
                out.append(
                    replace(o, runs=tuple(r for r in mine_results if not isinstance(r, str)))
                )
    return out
