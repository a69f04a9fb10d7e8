"""The client's wire models write the planner's defaults and bounds out as literals (they may
not import the planner): each one equals the planner's own, so that the two cannot drift apart.

A wire default in degrees is the planner's radians to the 6 decimals it is written with
(``eps2`` 0.002 rad/step is 0.114592 deg/step on the wire); every other default is equal.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel

from planner.control.config import FilterConfig, ReplanPolicy, StepPolicy
from planner.control.law import ControllerGains
from planner.estimation.gating import GateConfig
from planner.model import centre_line, keep_out, units
from planner.model import problem as pp
from planner.model.roadway import Roadway
from planner.model.vehicle import VEHICLE_RANGES, Slip, Vehicle
from planner.sim.plant import NoiseModel
from roadheader_client.models import (
    ControllerModel,
    FilterModel,
    GateModel,
    LimitsModel,
    NoiseModelIn,
    ReplanModel,
    RequirementsModel,
    RoadwayModel,
    SlipModel,
    StepPolicyModel,
    VehicleModel,
)
from roadheader_client.models import keep_out as wire_keep_out
from roadheader_client.models import plans as wire_plans
from roadheader_client.models import roadway as wire_roadway
from roadheader_client.models import units as wire_units

PAIRS: list[tuple[type[BaseModel], Any, dict[str, str]]] = [
    (VehicleModel, Vehicle(), {}),
    (LimitsModel, pp.Limits(), {}),
    (RequirementsModel, pp.Requirements(), {}),
    (SlipModel, Slip(), {}),
    (
        ControllerModel,
        ControllerGains(),
        {
            "k1_per_step": "k1",
            "k2_per_step": "k2",
            "eps1_m_per_step": "eps1",
            "eps2_deg_per_step": "eps2",
            "delta1_m": "delta1",
            "delta2_deg": "delta2",
            "k_lateral_per_m": "k_lateral",
        },
    ),
    (FilterModel, FilterConfig(), {}),
    (ReplanModel, ReplanPolicy(), {}),
    (StepPolicyModel, StepPolicy(), {}),
    (GateModel, GateConfig(), {}),
    (NoiseModelIn, NoiseModel(), {}),
]
"""Each wire model of parameters, the planner's default of them, and the planner's names of the
wire fields where they are not the wire name with ``_rad`` for ``_deg``."""


def _planner_value(planner: Any, renames: dict[str, str], wire_name: str) -> Any:
    name = renames.get(wire_name, wire_name.replace("_deg", "_rad"))
    assert name in {f.name for f in dataclasses.fields(planner)}, f"{wire_name}: no {name}"
    return getattr(planner, name)


@pytest.mark.parametrize(
    ("model", "planner", "renames"), PAIRS, ids=[model.__name__ for model, _, _ in PAIRS]
)
def test_every_wire_default_is_the_planners(
    model: type[BaseModel], planner: Any, renames: dict[str, str]
) -> None:
    for name, field in model.model_fields.items():
        wire = field.get_default(call_default_factory=True)
        expected = _planner_value(planner, renames, name)
        if "_deg" in name:
            assert wire == round(math.degrees(expected), 6), name
        else:
            assert wire == expected and type(wire) is type(expected), name


def test_the_roadway_default_is_the_planners() -> None:
    wire, planner = RoadwayModel(), Roadway()
    assert (wire.point.x_m, wire.point.y_m) == (planner.point_x_m, planner.point_y_m)
    assert math.radians(wire.heading_deg) == planner.heading_rad
    assert (wire.width_m, wire.centre_line) == (planner.width_m, planner.centre_line)


def test_the_wire_bounds_are_the_planners() -> None:
    assert wire_plans.VEHICLE_RANGES == VEHICLE_RANGES
    for name, (lo, hi) in VEHICLE_RANGES.items():  # and the schema states them
        schema = VehicleModel.model_json_schema()["properties"][name]
        assert (schema["minimum"], schema["maximum"]) == (lo, hi), name
    assert wire_plans.MAX_STEPS_CAP == pp.MAX_STEPS_CAP
    assert wire_plans.MAX_FOLLOW_ON_STEPS == pp.MAX_FOLLOW_ON_STEPS
    assert wire_roadway.MAX_ELEMENTS == centre_line.MAX_ELEMENTS
    assert wire_keep_out.MAX_ZONES == keep_out.MAX_ZONES
    assert wire_keep_out.MAX_ZONE_VERTICES == keep_out.MAX_ZONE_VERTICES


EDGES = [0.0, -0.0, 90.0, -90.0, 180.0, -180.0, 360.0, -360.0, 450.0, -1e-17, 1e-17, 359.99999]


@given(angle_deg=st.floats(-3600.0, 3600.0) | st.sampled_from(EDGES))
def test_the_wire_bearings_are_the_planners(angle_deg: float) -> None:
    assert wire_units.bearing_from_heading_deg(angle_deg) == units.bearing_from_heading_deg(
        angle_deg
    )
    assert wire_units.heading_from_bearing_deg(angle_deg) == units.heading_from_bearing_deg(
        angle_deg
    )
