"""How a problem says what to fix: validation errors as dotted field paths and messages, a
did-you-mean for an unknown field, the content type a body needs, and a hint when a start
heading of an infeasible plan looks like radians. ``api.problems`` builds the problems from
these.

Hints are worded here and nowhere else; each is a sentence the client can show as it is::

    unknown field           limits.max_stpes: Extra inputs are not permitted; did you mean
                            'max_steps'?
    a body that is not JSON send JSON with Content-Type: application/json (got text/plain)
    a heading in radians    start.heading_deg is 1.5708: angles are in degrees; if you meant
                            1.5708 rad, send 90 (plan-infeasible's ``hint``)
"""

from __future__ import annotations

import difflib
import math
import types
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel
from starlette.requests import Request

from api.schemas import ELEMENT_KINDS, FieldErrorOut, PoseModel
from planner.model.errors import PlanInfeasible, PlannerError

JSON_HINT = "send JSON with Content-Type: application/json"


# --- validation errors -------------------------------------------------------------------------


def field_path(loc: Sequence[int | str], prefix: Sequence[int | str] = ()) -> str:
    """A pydantic error location as a dotted path; a leading ``body`` is dropped.

    >>> field_path(("body", "limits", "max_step_m"))
    'limits.max_step_m'
    >>> field_path(("limits", "max_steps"), ("variants", 1))
    'variants.1.limits.max_steps'
    >>> field_path(("body", "roadway", "centre_line", "elements", 2, "arc", "radius_m"))
    'roadway.centre_line.elements.2.radius_m'
    """
    parts = list(prefix) + list(loc)
    if parts and parts[0] == "body":
        parts = parts[1:]
    # pydantic names a tagged union's member after the list index: not part of the field's path
    parts = [
        p
        for i, p in enumerate(parts)
        if not (p in ELEMENT_KINDS and i and isinstance(parts[i - 1], int))
    ]
    return ".".join(str(p) for p in parts) or "body"


def _message(err: dict[str, Any], model: type[BaseModel] | None) -> str:
    msg = str(err.get("msg", "invalid"))
    if err.get("type") == "json_invalid":
        error = (err.get("ctx") or {}).get("error")
        pos = err.get("loc", ("body", None))[-1]
        return f"malformed JSON at character {pos}: {error}" if error else "malformed JSON"
    if err.get("type") == "extra_forbidden" and model is not None:
        guess = did_you_mean(model, tuple(err.get("loc", ())))
        if guess:
            return f"{msg}; did you mean {guess!r}?"
    return msg


def field_errors(
    errors: Iterable[Any],
    prefix: Sequence[int | str] = (),
    model: type[BaseModel] | None = None,
) -> list[FieldErrorOut]:
    """pydantic/FastAPI validation errors as ``{"field", "message", "type"}`` entries; with the
    validated ``model``, an unknown field's message names the closest field it may have meant.

    A pose with neither direction is ``<pose>.heading_deg`` missing (as it was before
    ``bearing_deg``), one with both is ``<pose>`` (``direction_conflict``); both messages name
    both fields.
    """
    out = []
    for err in errors:
        loc, kind = tuple(err.get("loc", ())), str(err.get("type"))
        if kind == "json_invalid":
            loc = ("body",)
        if kind == "direction_missing":  # a pose without a direction: its heading is missing
            loc, kind = (*loc, "heading_deg"), "missing"
        out.append(
            FieldErrorOut(field=field_path(loc, prefix), message=_message(err, model), type=kind)
        )
    return out


# --- did you mean ------------------------------------------------------------------------------


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The wire models an annotation holds (through Optional, unions, lists and Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = get_origin(annotation)
    if origin is Annotated:
        return _models(get_args(annotation)[0])
    if origin in (Union, types.UnionType, list, tuple):
        return [m for arg in get_args(annotation) for m in _models(arg)]
    return []


def did_you_mean(model: type[BaseModel], loc: Sequence[int | str]) -> str | None:
    """The field of the model at ``loc``'s parent closest to its last part, if one is close.

    ``loc`` is a pydantic location within ``model`` (a leading ``body``, list indices and a
    tagged union's member name are passed over).

    >>> from api.schemas import PlanRequestModel
    >>> did_you_mean(PlanRequestModel, ("body", "limits", "max_stpes"))
    'max_steps'
    >>> did_you_mean(PlanRequestModel, ("body", "start", "bearing"))
    'bearing_deg'
    """
    *parents, name = loc
    candidates = [model]
    for part in parents:
        if isinstance(part, int):
            continue
        inner = [
            m
            for c in candidates
            if part in c.model_fields
            for m in _models(c.model_fields[part].annotation)
        ]
        candidates = inner or candidates  # "body" and a union member's name are not fields
    fields = sorted({f for c in candidates for f in c.model_fields})
    close = difflib.get_close_matches(str(name), fields, n=1, cutoff=0.6)
    return close[0] if close else None


def body_model(request: Request) -> type[BaseModel] | None:
    """The wire model of the route's JSON body (None for a route without one)."""
    body_field = getattr(request.scope.get("route"), "body_field", None)
    annotation = getattr(getattr(body_field, "field_info", None), "annotation", None)
    models = _models(annotation)
    return models[0] if len(models) == 1 else None


# --- content type ------------------------------------------------------------------------------


def not_json(request: Request) -> str | None:
    """The message for a body sent without a JSON content type; None when it has one."""
    content_type = request.headers.get("content-type", "")
    media = content_type.split(";", 1)[0].strip().lower()
    if media == "application/json" or media.endswith("+json"):
        return None
    return f"{JSON_HINT} (got {content_type or 'no Content-Type'})"


# --- radians -----------------------------------------------------------------------------------


def radians_hint(field: str, pose: PoseModel) -> str | None:
    """A hint when the pose's direction (as sent) looks like radians: ``0 < |angle| < 2 pi``.

    >>> radians_hint("start", PoseModel(x_m=0.0, y_m=0.0, heading_deg=1.5708))
    'start.heading_deg is 1.5708: angles are in degrees; if you meant 1.5708 rad, send 90.0002'
    >>> radians_hint("start", PoseModel(x_m=0.0, y_m=0.0, heading_deg=95.0)) is None
    True
    """
    name, value = pose.given_deg
    if not 0.0 < abs(value) < 2.0 * math.pi:
        return None
    return (
        f"{field}.{name} is {value:g}: angles are in degrees; "
        f"if you meant {value:g} rad, send {math.degrees(value):.6g}"
    )


def note_radians(exc: PlannerError, field: str, pose: PoseModel) -> None:
    """Add ``radians_hint`` to ``exc`` when it is a PlanInfeasible (as an exception note, which
    ``api.problems.planner_problem`` answers as the problem's ``hint``)."""
    hint = radians_hint(field, pose)
    if isinstance(exc, PlanInfeasible) and hint and hint not in getattr(exc, "__notes__", ()):
        exc.add_note(hint)


@contextmanager
def hint_radians(field: str, pose: PoseModel) -> Iterator[None]:
    """``note_radians`` on a planner error raised in the block."""
    try:
        yield
    except PlannerError as exc:
        note_radians(exc, field, pose)
        raise
