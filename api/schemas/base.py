"""The server's side of the shared wire pieces (``roadheader_client.models.base``: number types,
the strict base model, poses): poses from the planner's radians, and the field paths of planner
errors raised for a nested request."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

from planner.model.errors import InvalidGeometry, InvalidParameter, PlanInfeasible, PlannerError
from planner.model.units import bearing_from_heading_deg
from roadheader_client.models.base import PoseOut


def pose_out(x_m: float, y_m: float, heading_rad: float) -> PoseOut:
    heading_deg = math.degrees(heading_rad)
    return PoseOut(
        x_m=x_m, y_m=y_m, heading_deg=heading_deg, bearing_deg=bearing_from_heading_deg(heading_deg)
    )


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
