"""Poses given as a surveyor's bearing (clockwise from grid north) instead of a heading
(counter-clockwise from the mine frame's +x, east): exactly one of the two in every pose of a
request, both in every pose of an answer, and a request given by bearing is the request given by
the equivalent heading. Also the radians hint of an infeasible plan (it needs plans, as these
tests do; the other hints are in tests/api/test_problem_hints.py)."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from typing import Any

import httpx
import jsonschema
import pytest
from pydantic import ValidationError

from api.cli.plan import format_plan
from api.problem_hints import radians_hint
from api.problems import PROBLEM_BASE
from api.schemas import (
    PlanOut,
    PoseModel,
    PoseOut,
    SimulationRequestModel,
    pose_out,
    simulation_to_planner,
)
from tests.api.conftest import TRACKING_PLAN_REQUEST, WORKED_START, raw, service

pytestmark = pytest.mark.anyio

BEARING_START = {"x_m": 0.8, "y_m": 0.0, "bearing_deg": 355.0}
"""The worked example's start (heading 95 deg: 5 deg west of north) as a bearing."""
BEARING_PLAN_REQUEST: dict[str, Any] = {**TRACKING_PLAN_REQUEST, "start": BEARING_START}


@pytest.fixture(scope="module")
async def http(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[httpx.AsyncClient]:
    async with service(tmp_path_factory.mktemp("bearings"), warm_steps=(20,)) as client:
        yield raw(client)


def _circular_deg(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def _poses(node: Any) -> list[dict[str, Any]]:
    """Every pose of an answer: a dict with x_m, y_m and heading_deg (nested anywhere)."""
    if isinstance(node, list):
        return [p for item in node for p in _poses(item)]
    if not isinstance(node, dict):
        return []
    own = [node] if {"x_m", "y_m", "heading_deg"} <= set(node) else []
    return own + [p for value in node.values() for p in _poses(value)]


def _timeless(node: Any) -> Any:
    """An answer without its measured times (``solve_time_ms``, ``refine_time_ms``)."""
    if isinstance(node, list):
        return [_timeless(item) for item in node]
    if isinstance(node, dict):
        return {k: _timeless(v) for k, v in node.items() if not k.endswith("_time_ms")}
    return node


def _assert_both_directions(answer: Any) -> int:
    poses = _poses(answer)
    for pose in poses:
        assert 0.0 <= pose["bearing_deg"] < 360.0
        assert _circular_deg(pose["bearing_deg"], 90.0 - pose["heading_deg"]) <= 1e-9, pose
    return len(poses)


# --- requests ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "suffix", "kind"),
    [
        (
            {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0, "bearing_deg": 355.0},
            "",
            "direction_conflict",
        ),
        # neither: the heading is missing, at the field path it always had
        ({"x_m": 0.8, "y_m": 0.0}, ".heading_deg", "missing"),
    ],
    ids=["both", "neither"],
)
async def test_exactly_one_direction_or_a_422_naming_both(
    http: httpx.AsyncClient, pose: dict[str, float], suffix: str, kind: str
) -> None:
    for path, body, field in (
        ("/v1/plans", {"start": pose}, "start"),
        ("/v1/sessions", {"plan_request": {"start": pose}}, "plan_request.start"),
        ("/v1/simulations", {"plan_request": {"start": pose}}, "plan_request.start"),
        ("/v1/sessions/ses-x/measurements", {"sequence": 1, "pose": pose}, "pose"),
        ("/v1/sessions/ses-x/relocalise", {"sequence": 2, "pose": pose}, "pose"),
    ):
        response = await http.post(path, json=body)
        assert response.status_code == 422, path
        (error,) = response.json()["errors"]
        assert (error["field"], error["type"]) == (field + suffix, kind), path
        assert error["message"] == (
            "give exactly one of heading_deg (from +x, east, counter-clockwise) and bearing_deg "
            "(from grid north, clockwise)"
        )
    if kind == "direction_conflict":  # a variant's start without a direction keeps the base's
        compare = {"base": TRACKING_PLAN_REQUEST, "variants": [{"name": "v", "start": pose}]}
        (error,) = (await http.post("/v1/plans/compare", json=compare)).json()["errors"]
        assert (error["field"], error["type"]) == ("variants.0.start", kind)


def test_a_bearing_becomes_its_heading_and_serialises_as_it() -> None:
    for bearing, heading in ((0.0, 90.0), (90.0, 0.0), (355.0, 95.0), (180.0, -90.0)):
        pose = PoseModel.model_validate({"x_m": 1.0, "y_m": 2.0, "bearing_deg": bearing})
        assert pose.heading_deg == heading
        assert pose.heading_rad == math.radians(heading)
        assert pose.model_dump() == {"x_m": 1.0, "y_m": 2.0, "heading_deg": heading}
    simulation = SimulationRequestModel.model_validate({"plan_request": BEARING_PLAN_REQUEST})
    assert simulation_to_planner(simulation).request.start.heading_rad == math.radians(95.0)


def test_every_answered_pose_has_its_bearing() -> None:
    # north, east, and a heading past a whole turn
    for heading, bearing in ((90.0, 0.0), (0.0, 90.0), (-90.0, 180.0), (450.0, 0.0)):
        assert pose_out(0.0, 0.0, math.radians(heading)).bearing_deg == pytest.approx(bearing)
    # a pose stored before the field existed gets it from its heading
    old = {"x_m": 1.0, "y_m": 2.0, "heading_deg": 92.0}
    assert PoseOut.model_validate(old).bearing_deg == 358.0


# --- the same request --------------------------------------------------------------------------


async def test_a_plan_posted_with_a_bearing_is_the_plan_posted_with_the_heading(
    http: httpx.AsyncClient,
) -> None:
    by_heading = await http.post("/v1/plans", json=TRACKING_PLAN_REQUEST)
    by_bearing = await http.post("/v1/plans", json=BEARING_PLAN_REQUEST)
    assert by_heading.status_code == by_bearing.status_code == 200
    plan = by_bearing.json()
    assert _timeless(plan) == _timeless(by_heading.json())  # the same plan, the same plan_id
    assert _assert_both_directions(plan) == len(plan["steps"])
    # the plan ends on the default line x = 2, heading north: bearing 0 (within the 0.2 deg)
    last = [s for s in plan["steps"] if s["section"] == "transition"][-1]["pose"]
    assert _circular_deg(last["bearing_deg"], 0.0) <= 0.2 + 1e-6
    table = format_plan(PlanOut.model_validate(plan)).splitlines()
    assert "bearing [deg]" in table[0]
    first = plan["steps"][0]["pose"]
    assert f"{first['heading_deg']:.3f} {first['bearing_deg']:>13.3f}" in table[2]


async def test_a_compare_variant_may_turn_the_start_by_bearing(http: httpx.AsyncClient) -> None:
    body = {
        "base": TRACKING_PLAN_REQUEST,
        "variants": [
            {"name": "heading"},
            {"name": "bearing", "start": {"bearing_deg": 355.0}},
            {"name": "west", "start": {"bearing_deg": 354.0}},
        ],
    }
    response = await http.post("/v1/plans/compare", json=body)
    assert response.status_code == 200, response.text
    heading, bearing, west = response.json()["rows"]
    assert _timeless(bearing["plan"]) == _timeless(heading["plan"])
    assert west["plan"]["plan_id"] != heading["plan"]["plan_id"]  # heading 96: another request


async def test_a_session_tracks_poses_given_by_bearing(http: httpx.AsyncClient) -> None:
    created = await http.post("/v1/sessions", json={"plan_request": BEARING_PLAN_REQUEST})
    assert created.status_code == 201, created.text
    session = created.json()
    assert session["plan"]["steps"][0]["pose"]["bearing_deg"] > 0  # answered with bearings
    sid = session["session_id"]
    pose = {"x_m": WORKED_START["x_m"], "y_m": WORKED_START["y_m"], "bearing_deg": 355.0}
    answer = await http.post(f"/v1/sessions/{sid}/measurements", json={"sequence": 1, "pose": pose})
    assert answer.status_code == 200, answer.text
    data = answer.json()
    assert data["measurement"]["accepted"]
    assert _assert_both_directions(data) >= 2  # estimate and reference
    assert _circular_deg(data["estimate"]["pose"]["bearing_deg"], 355.0) <= 1.0
    # the retry of sequence 1 given by the equivalent heading is the same body
    again = {"sequence": 1, "pose": {**WORKED_START}}
    replay = await http.post(f"/v1/sessions/{sid}/measurements", json=again)
    assert replay.status_code == 200 and replay.json() == data
    stored = (await http.get(f"/v1/sessions/{sid}")).json()
    assert stored["history"][0]["request"]["pose"] == WORKED_START  # stored as its heading


# --- the radians hint --------------------------------------------------------------------------


async def test_an_infeasible_plan_from_a_heading_in_radians_gets_a_hint(
    http: httpx.AsyncClient,
) -> None:
    # the worked example's 95 deg sent as radians (1.658): across the roadway, no plan
    start = {"x_m": 0.8, "y_m": 0.0, "heading_deg": 1.658}
    response = await http.post("/v1/plans", json={**TRACKING_PLAN_REQUEST, "start": start})
    assert response.status_code == 422
    problem = response.json()
    assert problem["type"] == PROBLEM_BASE + "plan-infeasible"
    assert problem["hint"] == (
        "start.heading_deg is 1.658: angles are in degrees; if you meant 1.658 rad, send 94.9964"
    )


def test_the_radians_hint_names_the_direction_as_sent() -> None:
    """A bearing in radians is small: its heading (90 - b) is near north, which this scene
    plans, so the hint's wording is checked on the function."""
    bearing = PoseModel(x_m=0.0, y_m=0.0, bearing_deg=6.196)  # 355 deg in radians
    assert radians_hint("start", bearing) == (
        "start.bearing_deg is 6.196: angles are in degrees; if you meant 6.196 rad, send 355.005"
    )
    for value in (0.0, 2.0 * math.pi, -7.0, 95.0):  # 0 is 0 either way; the rest are degrees
        assert radians_hint("start", PoseModel(x_m=0.0, y_m=0.0, heading_deg=value)) is None
    assert radians_hint("start", PoseModel(x_m=0.0, y_m=0.0, heading_deg=-1.5)) is not None


async def test_the_radians_hint_names_the_nested_start(http: httpx.AsyncClient) -> None:
    radians = {**TRACKING_PLAN_REQUEST, "start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 1.658}}
    response = await http.post("/v1/sessions", json={"plan_request": radians})
    assert response.status_code == 422
    assert response.json()["hint"].startswith("plan_request.start.heading_deg is 1.658:")
    compare = {
        "base": TRACKING_PLAN_REQUEST,
        "variants": [{"name": "rad", "start": radians["start"]}],
    }
    (row,) = (await http.post("/v1/plans/compare", json=compare)).json()["rows"]
    assert row["error"]["hint"].startswith("start.heading_deg is 1.658:")


async def test_an_infeasible_plan_in_degrees_gets_no_hint(http: httpx.AsyncClient) -> None:
    across = {**TRACKING_PLAN_REQUEST, "start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 10.0}}
    response = await http.post("/v1/plans", json=across)  # 10 > 2 pi: degrees, no hint
    assert response.status_code == 422
    assert response.json()["type"] == PROBLEM_BASE + "plan-infeasible"
    assert "hint" not in response.json()


POSES = [
    {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0},
    {"x_m": 0.8, "y_m": 0.0, "bearing_deg": 355.0},
    {"x_m": 0.8, "y_m": 0.0},
    {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0, "bearing_deg": 355.0},
    {"x_m": 0.8, "y_m": 0.0, "heading_deg": None, "bearing_deg": 355.0},
    {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0, "bearing_deg": None},
    {"x_m": 0.8, "y_m": 0.0, "heading_deg": "95"},
]


@pytest.mark.parametrize("pose", POSES)
def test_the_schema_and_the_service_agree_on_poses(pose: dict[str, Any]) -> None:
    """The published schema (an anyOf of the closed heading and bearing forms) admits exactly the
    poses the service takes: two methods, one answer."""
    schema = {**PoseModel.model_json_schema(ref_template="#/$defs/{model}")}
    schema_ok = jsonschema.Draft202012Validator(schema).is_valid(pose)
    try:
        PoseModel.model_validate(pose)
        service_ok = True
    except ValidationError:
        service_ok = False
    assert schema_ok == service_ok == (pose in POSES[:2])
