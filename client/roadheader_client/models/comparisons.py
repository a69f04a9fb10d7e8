"""Wire models of ``POST /v1/plans/compare``: variants as partial plan requests over a base,
and the answer's rows."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args

from pydantic import BaseModel, Field, create_model

from roadheader_client.models.base import INTEGRAL, PlannerName, PoseModel, Wire
from roadheader_client.models.keep_out import KeepOutList
from roadheader_client.models.plans import (
    MAX_FOLLOW_ON_STEPS,
    LimitsModel,
    MetricsOut,
    PlanOut,
    PlanRequestModel,
    RequirementsModel,
    SlipModel,
    VehicleModel,
)
from roadheader_client.models.problems import ProblemOut
from roadheader_client.models.roadway import RoadwayModel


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
    follow_on_steps: Annotated[int, Field(ge=0, le=MAX_FOLLOW_ON_STEPS), INTEGRAL] | None = Field(
        default=None, description="Override of base.follow_on_steps."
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
