"""Wire models of ``POST /v1/plans/compare``: variants as partial plan requests over a base,
and the answer's rows."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args

from pydantic import BaseModel, Field, create_model

from api.schemas.base import INTEGRAL, PlannerName, PoseModel, Wire
from api.schemas.keep_out import KeepOutList
from api.schemas.plans import (
    LimitsModel,
    MetricsOut,
    PlanOut,
    PlanRequestModel,
    RequirementsModel,
    SlipModel,
    VehicleModel,
)
from api.schemas.problems import ProblemOut
from api.schemas.roadway import RoadwayModel
from planner.model import problem as pp

DIRECTIONS = ("heading_deg", "bearing_deg")
"""The two ways a pose gives its direction (``PoseModel``): exactly one of them."""


def _patch_model(model: type[BaseModel]) -> type[BaseModel]:
    """``model`` with every field optional (nested wire models patched too), for overrides."""
    fields: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        ann: Any = info.annotation
        if isinstance(ann, type) and issubclass(ann, Wire):
            ann = _patch_model(ann)
        if info.metadata:
            ann = Annotated[ann, *info.metadata]
        fields[name] = (ann | None, Field(default=None, description=info.description))
    return create_model(f"{model.__name__}Patch", __base__=Wire, **fields)


if TYPE_CHECKING:  # mypy sees the full models; at run time every field of a patch is optional
    PosePatch = PoseModel
    RoadwayPatch = RoadwayModel
    VehiclePatch = VehicleModel
    LimitsPatch = LimitsModel
    RequirementsPatch = RequirementsModel
    SlipPatch = SlipModel
else:
    PosePatch = _patch_model(PoseModel)
    RoadwayPatch = _patch_model(RoadwayModel)
    VehiclePatch = _patch_model(VehicleModel)
    LimitsPatch = _patch_model(LimitsModel)
    RequirementsPatch = _patch_model(RequirementsModel)
    SlipPatch = _patch_model(SlipModel)


class VariantModel(Wire):
    """One row of a comparison: a planner and the parts of the base request it overrides."""

    name: Annotated[str, Field(min_length=1, max_length=64)] = Field(
        description="The row's name, unique in the request."
    )
    planner: PlannerName = Field(default="optimal", description="The optimiser or a baseline.")
    start: PosePatch | None = Field(default=None, description="Overrides of base.start.")
    roadway: RoadwayPatch | None = Field(default=None, description="Overrides of base.roadway.")
    vehicle: VehiclePatch | None = Field(default=None, description="Overrides of base.vehicle.")
    limits: LimitsPatch | None = Field(default=None, description="Overrides of base.limits.")
    requirements: RequirementsPatch | None = Field(
        default=None, description="Overrides of base.requirements."
    )
    slip: SlipPatch | None = Field(default=None, description="Overrides of base.slip.")
    follow_on_steps: Annotated[int, Field(ge=0, le=pp.MAX_FOLLOW_ON_STEPS), INTEGRAL] | None = (
        Field(default=None, description="Override of base.follow_on_steps.")
    )
    quality: Literal["fast", "best"] | None = Field(
        default=None, description="The variant's plan quality; unset: the base's (the CLI: best)."
    )
    keep_out: KeepOutList | None = Field(
        default=None, description="The variant's keep-out zones, in place of the base's ([]: none)."
    )

    def overrides(self) -> dict[str, Any]:
        """The fields this variant sets, as nested dicts (what it merges onto the base).

        A null overrides nothing where the plan request cannot hold a null (``"limits": null``
        or ``"limits": {"max_steps": null}`` keep the base's limits); where it can
        (``requirements.final_along_min_m``) the null is the override.
        """
        data = self.model_dump(exclude_unset=True, exclude={"name", "planner"})
        return _without_nulls(data, PlanRequestModel)


def _nullable(annotation: Any) -> bool:
    return annotation is None or type(None) in get_args(annotation)


def _without_nulls(data: dict[str, Any], model: type[BaseModel]) -> dict[str, Any]:
    """``data`` less the nulls of fields of ``model`` that cannot be null (nested too)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        annotation = model.model_fields[key].annotation
        if value is None and not _nullable(annotation):
            continue
        if (
            isinstance(value, dict)
            and isinstance(annotation, type)
            and issubclass(annotation, BaseModel)
        ):
            value = _without_nulls(value, annotation)
        out[key] = value
    return out


MAX_VARIANTS = 8
"""Most variants one ``POST /v1/plans/compare`` may ask for."""


class CompareRequestModel(Wire):
    """Body of ``POST /v1/plans/compare``."""

    base: PlanRequestModel = Field(description="The plan request every variant starts from.")
    variants: Annotated[list[VariantModel], Field(min_length=1, max_length=MAX_VARIANTS)] = Field(
        description="The rows: each a planner and overrides deep-merged onto base."
    )


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` deep-merged onto ``base`` (dicts merge key by key, anything else replaces).

    >>> merge({"limits": {"max_steps": 15, "max_step_m": 0.8}}, {"limits": {"max_steps": 20}})
    {'limits': {'max_steps': 20, 'max_step_m': 0.8}}
    """
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def merge_request(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A variant's ``override`` merged onto the plan request ``base`` (``merge``), where one form
    of the roadway replaces the other: a variant's ``roadway.centre_line`` drops the base's
    ``point`` and ``heading_deg``, and a variant's ``point`` or ``heading_deg`` the base's
    ``centre_line`` (a variant that gives both gets the error a request with both gets); a
    variant's start ``bearing_deg`` or ``heading_deg`` replaces the base's direction likewise
    (a null one overrides nothing).

    >>> base = {"roadway": {"point": {"x_m": 2.0, "y_m": 0.0}, "heading_deg": 90.0}}
    >>> line = {"start": {"x_m": 0.0, "y_m": 0.0}, "heading_deg": 0.0, "elements": []}
    >>> merge_request(base, {"roadway": {"centre_line": line}})["roadway"] == {"centre_line": line}
    True
    >>> start = {"start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}}
    >>> merge_request(start, {"start": {"bearing_deg": 354.0, "heading_deg": None}})["start"]
    {'x_m': 0.8, 'y_m': 0.0, 'bearing_deg': 354.0}
    >>> merge_request(start, {"start": {"x_m": 1.0, "heading_deg": None}})["start"]
    {'x_m': 1.0, 'y_m': 0.0, 'heading_deg': 95.0}
    """
    out = merge(base, override)
    road, merged = override.get("roadway"), out.get("roadway")
    if isinstance(road, dict) and isinstance(merged, dict):
        merged = dict(merged)
        if road.get("centre_line") is not None:
            for key in ("point", "heading_deg"):
                if key not in road:
                    merged.pop(key, None)
        elif ("point" in road or "heading_deg" in road) and "centre_line" not in road:
            merged.pop("centre_line", None)
        out["roadway"] = merged
    start, merged = override.get("start"), out.get("start")
    if isinstance(start, dict) and isinstance(merged, dict):
        given = {k for k in DIRECTIONS if start.get(k) is not None}  # a null overrides nothing
        kept = given or {k for k in DIRECTIONS if base.get("start", {}).get(k) is not None}
        out["start"] = {k: v for k, v in merged.items() if k not in DIRECTIONS or k in kept}
        out["start"].update({k: base["start"][k] for k in kept - given})
    return out


class CompareRowOut(BaseModel):
    """One variant's outcome: its plan, or the problem why it has none."""

    name: str = Field(description="The variant's name.")
    planner: PlannerName = Field(description="The variant's planner.")
    metrics: MetricsOut | None = Field(description="The plan's metrics; null without a plan.")
    plan: PlanOut | None = Field(description="The plan; null without one (see error).")
    error: ProblemOut | None = Field(
        default=None, description="Why this variant has no plan (plan-infeasible, solver-failed)."
    )


class CompareOut(BaseModel):
    """200 answer of ``POST /v1/plans/compare``: one row per variant, in order."""

    rows: list[CompareRowOut] = Field(description="One row per variant, in order.")
