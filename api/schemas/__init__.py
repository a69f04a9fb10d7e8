"""Wire models of the v1 contract and their conversion to and from planner types.

The models themselves are the client's (``roadheader_client.models``: pydantic alone, so that
the client distribution needs no planner); this package re-exports every one of them and adds the
server's side: each request model to the planner's dataclass (``plan_request_to_planner``,
``session_to_planner``, ``simulation_to_planner``, ...) and each planner result to its answer
model (``plan_out``, ``measurement_out``, ``simulation_out``, ...).

JSON, SI units, the unit in every numeric field's name, angles in degrees, the mine frame of
docs/model.md. Field names are fixed by the contract (docs/api.md); fields may be added. Every
model is strict (no string-to-number coercion), rejects unknown fields, and rejects NaN and
infinities, so bad input fails here with the offending field's path.

Modules, each the conversions of its part of ``roadheader_client.models``: ``base`` (poses,
field-path prefixes), ``roadway`` (the straight form or a centre line with bends; the answer's
corridor), ``keep_out`` (keep-out zones), ``plans`` (plans), ``comparisons`` (merging a
variant onto the base), ``tracker`` (the tracker's parameters and one step's outputs, shared by
sessions and simulations), ``sessions`` (tracking sessions), ``simulations`` (closed-loop runs).
Import the models and conversions from this package.
"""

from __future__ import annotations

from api.schemas.base import pose_out, prefixed, prefixed_errors, wire_field
from api.schemas.comparisons import merge, merge_request
from api.schemas.keep_out import zones_to_planner
from api.schemas.plans import plan_id_for, plan_out, plan_request_to_planner
from api.schemas.roadway import centre_line_to_planner, roadway_to_planner
from api.schemas.sessions import measurement_out, session_to_planner
from api.schemas.simulations import noise_to_planner, simulation_out, simulation_to_planner
from api.schemas.tracker import (
    check_out,
    command_out,
    controller_model,
    faults_out,
    filter_to_planner,
    gains_to_planner,
    gate_to_planner,
    pose_array_out,
    pose_error_out,
    replan_to_planner,
    step_policy_to_planner,
)
from roadheader_client import models as _wire
from roadheader_client.models import *  # noqa: F403 (every wire model, as _wire.__all__ lists them)

__all__ = [
    "centre_line_to_planner",
    "check_out",
    "command_out",
    "controller_model",
    "faults_out",
    "filter_to_planner",
    "gains_to_planner",
    "gate_to_planner",
    "measurement_out",
    "merge",
    "merge_request",
    "noise_to_planner",
    "plan_id_for",
    "plan_out",
    "plan_request_to_planner",
    "pose_array_out",
    "pose_error_out",
    "pose_out",
    "prefixed",
    "prefixed_errors",
    "replan_to_planner",
    "roadway_to_planner",
    "session_to_planner",
    "simulation_out",
    "simulation_to_planner",
    "step_policy_to_planner",
    "wire_field",
    "zones_to_planner",
]
__all__ += _wire.__all__
