"""Shared pieces of the wire models: bounded number types, the strict base model, poses and
wheel speeds."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    GetJsonSchemaHandler,
    field_validator,
    model_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema, PydanticCustomError

from roadheader_client.models.units import bearing_from_heading_deg, heading_from_bearing_deg

# Bounded, finite numbers: absurd magnitudes are input errors, not work for the solver.
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)]
Angle = Annotated[float, Field(allow_inf_nan=False, ge=-3600.0, le=3600.0)]
Length = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1000.0)]
SlipRatio = Annotated[float, Field(allow_inf_nan=False, ge=0.0, lt=1.0)]


def _integral(value: Any) -> Any:
    """A float with no fractional part as the int it is; anything else unchanged.

    JSON has one number type and JSON Schema's ``integer`` is any number without a fractional
    part, so ``2.0`` is the integer 2 under the published schema. The models are strict (no
    strings, no bools for numbers); this admits exactly the integral floats besides.
    """
    if type(value) is float and value.is_integer():
        return int(value)
    return value


INTEGRAL = BeforeValidator(_integral)
"""The last metadata of every integer field: ``Annotated[int, Field(...), INTEGRAL]`` (after
the constraints, which then stay ``minimum``/``maximum`` in the JSON schema)."""


def degrees_at_most(rad: float) -> float:
    """The largest angle [deg] that converts to at most ``rad`` (``math.radians`` rounds, and
    the planner checks its limits in radians: ``radians(degrees(0.1))`` is over 0.1)."""
    deg = math.degrees(rad)
    while math.radians(deg) > rad:
        deg = math.nextafter(deg, -math.inf)
    return deg


class Wire(BaseModel):
    """Base of every wire model: strict, closed, no NaN."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


def _always(_: Any) -> bool:
    return True


ONE_DIRECTION = (
    "give exactly one of heading_deg (from +x, east, counter-clockwise) and bearing_deg "
    "(from grid north, clockwise)"
)
HEADING_DESCRIPTION = "Heading: from +x (east), counter-clockwise [deg] (docs/model.md)."
BEARING_DESCRIPTION = "Bearing: from grid north (+y), clockwise [deg], as mine plans give it."


class HeadingPoseModel(Wire):
    """A pose whose direction is a heading (one form of ``PoseModel``, for its schema)."""

    x_m: Coord = Field(description="East of the mine frame's origin [m].")
    y_m: Coord = Field(description="North of the mine frame's origin [m].")
    heading_deg: Angle = Field(description=HEADING_DESCRIPTION)


class BearingPoseModel(Wire):
    """A pose whose direction is a bearing (one form of ``PoseModel``, for its schema)."""

    x_m: Coord = Field(description="East of the mine frame's origin [m].")
    y_m: Coord = Field(description="North of the mine frame's origin [m].")
    bearing_deg: Angle = Field(description=BEARING_DESCRIPTION + " Becomes heading 90 - bearing.")


class PoseModel(Wire):
    """A pose of the reference point P in the mine frame, its direction as a heading or a bearing.

    Exactly one of ``heading_deg`` and ``bearing_deg``; a bearing becomes the heading
    ``90 - bearing`` (``planner.model.units``), and the pose serialises as that heading alone
    (a pose given either way has one form: the same plan id, the same stored request).
    """

    x_m: Coord = Field(description="East of the mine frame's origin [m].")
    y_m: Coord = Field(description="North of the mine frame's origin [m].")
    heading_deg: Angle | None = Field(
        default=None,
        description=HEADING_DESCRIPTION + " Give it or bearing_deg.",
    )
    bearing_deg: Angle | None = Field(
        default=None,
        description=BEARING_DESCRIPTION + " Give it or heading_deg; becomes heading 90 - bearing.",
        exclude_if=_always,  # serialised as the heading it became
    )

    @classmethod
    def __get_pydantic_json_schema__(
        cls, core_schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        """Either form, as JSON Schema states "exactly one": an anyOf of the two closed poses
        (no object is both, so it is a oneOf that generators need not check for exclusivity; a
        model with both fields optional and a oneOf of "required" says the same, but generated
        clients then lose the class and schemathesis cannot draw one)."""
        forms = [handler(m.__pydantic_core_schema__) for m in (HeadingPoseModel, BearingPoseModel)]
        return {"anyOf": forms, "title": cls.__name__, "description": cls.__doc__}

    @field_validator("heading_deg", "bearing_deg", mode="before")
    @classmethod
    def _not_null(cls, value: Any) -> Any:
        if value is None:  # left out is the default; a null sent is not a direction
            raise PydanticCustomError("float_type", "Input should be a valid number")
        return value

    @model_validator(mode="after")
    def _one_direction(self) -> PoseModel:
        # The heading a bearing became is not a given field (not in model_fields_set): pydantic
        # runs this again on a pose passed as a model's field value, where both are set.
        heading_given = self.heading_deg is not None and "heading_deg" in self.model_fields_set
        bearing_given = self.bearing_deg is not None
        if heading_given == bearing_given:
            # neither is answered as heading_deg missing, as before bearings (api.problem_hints)
            kind = "direction_conflict" if heading_given else "direction_missing"
            raise PydanticCustomError(kind, ONE_DIRECTION)
        if self.bearing_deg is not None:
            self.__dict__["heading_deg"] = heading_from_bearing_deg(self.bearing_deg)
        return self

    @property
    def heading_rad(self) -> float:
        """The heading [rad] (set by validation: one of the two directions is given)."""
        assert self.heading_deg is not None  # the validator sets it
        return math.radians(self.heading_deg)

    @property
    def given_deg(self) -> tuple[str, float]:
        """The direction as sent: ``("heading_deg", h)`` or ``("bearing_deg", b)``."""
        if self.bearing_deg is not None:
            return "bearing_deg", self.bearing_deg
        assert self.heading_deg is not None
        return "heading_deg", self.heading_deg


class PointModel(Wire):
    x_m: Coord = Field(description="East of the mine frame's origin [m].")
    y_m: Coord = Field(description="North of the mine frame's origin [m].")


PlannerName = Literal["optimal", "arc", "pure_pursuit"]
"""Every planner a request may name (``planning.PLANNER_NAMES``; a test keeps them equal)."""


class PointOut(BaseModel):
    x_m: float = Field(description="East [m] (mine frame).")
    y_m: float = Field(description="North [m] (mine frame).")


class PoseOut(BaseModel):
    """A pose in the mine frame, its direction both as a heading and as a bearing."""

    x_m: float = Field(description="East [m] (mine frame).")
    y_m: float = Field(description="North [m] (mine frame).")
    heading_deg: float = Field(description=HEADING_DESCRIPTION)
    bearing_deg: float = Field(description=BEARING_DESCRIPTION + " In [0, 360).")

    @model_validator(mode="before")
    @classmethod
    def _with_bearing(cls, data: Any) -> Any:
        """Fill in the bearing of a pose stored before the field (from its heading)."""
        if isinstance(data, dict) and "bearing_deg" not in data and "heading_deg" in data:
            return {**data, "bearing_deg": bearing_from_heading_deg(data["heading_deg"])}
        return data


class WheelSpeedsOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from planner.model.vehicle.WheelSpeeds

    left_rad_s: float = Field(description="Left track's wheel speed [rad/s].")
    right_rad_s: float = Field(description="Right track's wheel speed [rad/s].")
    left_rpm: float = Field(description="Left track's wheel speed [rpm].")
    right_rpm: float = Field(description="Right track's wheel speed [rpm].")
