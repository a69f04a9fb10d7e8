"""Shared pieces of the wire models: bounded number types, the strict base model, poses, wheel
speeds, and the field paths of planner errors raised for a nested request."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from planner.model.errors import InvalidGeometry, InvalidParameter, PlanInfeasible, PlannerError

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


class PoseModel(Wire):
    """A pose of the reference point P in the mine frame."""

    x_m: Coord
    y_m: Coord
    heading_deg: Angle = Field(description="From +X (east), counter-clockwise [deg].")


class PointModel(Wire):
    x_m: Coord
    y_m: Coord


PlannerName = Literal["optimal", "arc", "pure_pursuit"]
"""Every planner a request may name (``planning.PLANNER_NAMES``; a test keeps them equal)."""


class PointOut(BaseModel):
    x_m: float
    y_m: float


class PoseOut(BaseModel):
    x_m: float
    y_m: float
    heading_deg: float


class WheelSpeedsOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from planner.model.vehicle.WheelSpeeds

    left_rad_s: float
    right_rad_s: float
    left_rpm: float
    right_rpm: float


def pose_out(x_m: float, y_m: float, heading_rad: float) -> PoseOut:
    return PoseOut(x_m=x_m, y_m=y_m, heading_deg=math.degrees(heading_rad))


_INDEX = re.compile(r"\[(\d+)\]")


def wire_field(path: str) -> str:
    """A planner field path in the wire's dotted form, list indices as ``.N`` (as pydantic's
    locations and ``variants.1.limits.max_steps`` have them).

    >>> wire_field("keep_out[0]")
    'keep_out.0'
    """
    return _INDEX.sub(r".\1", path)


def prefixed(exc: PlannerError, prefix: str) -> PlannerError:
    """``exc`` with ``prefix`` before the request fields it names (for a nested plan request).

    Field errors and the blocking requirements of an infeasible plan name paths of the plan
    request; in ``POST /v1/sessions`` and ``/v1/simulations`` that request is ``plan_request``.
    """
    if isinstance(exc, InvalidParameter | InvalidGeometry):
        return type(exc)(prefix + exc.field, exc.message)
    if isinstance(exc, PlanInfeasible):
        blocking = tuple(replace(r, requirement=prefix + r.requirement) for r in exc.blocking)
        return PlanInfeasible(exc.message, blocking)
    return exc


@contextmanager
def prefixed_errors(prefix: str) -> Iterator[None]:
    """Re-raise planner errors of the block with ``prefix`` before their field paths."""
    try:
        yield
    except PlannerError as exc:
        new = prefixed(exc, prefix)
        if new is exc:
            raise
        raise new from exc
