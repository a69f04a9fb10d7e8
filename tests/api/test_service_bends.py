"""Roadways with bends and keep-out zones over HTTP (issue 11): a plan on a line and arc with a
zone, its corridor checked against the bend's geometry worked by hand, every validation error
naming its field (the element's index included), the straight form and a straight centre line
giving the same plan, and the fields in sessions and comparisons."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import pytest
import shapely

from api.client import AsyncRoadheaderClient, ProblemError
from api.problems import PROBLEM_BASE, planner_problem
from api.schemas import PlanRequestModel, SessionCreateModel, plan_request_to_planner, prefixed
from planner.model.errors import PlanInfeasible, Relaxation
from tests.api.conftest import (
    AWAY_ZONE,
    BEND_CENTRE_LINE,
    BEND_ROADWAY,
    PLAN_BODY,
    WIRE_METRIC_KEYS,
    WORKED_START,
    raw,
    service,
)

pytestmark = pytest.mark.anyio

BEND_BODY: dict[str, Any] = {
    "start": WORKED_START,
    "roadway": BEND_ROADWAY,
    "keep_out": [AWAY_ZONE],
}


@pytest.fixture(scope="module")
async def client(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[AsyncRoadheaderClient]:
    async with service(tmp_path_factory.mktemp("bends")) as c:
        yield c


# --- the bend by hand ----------------------------------------------------------------------------

CENTRE = np.array([32.0, 5.0])  # of the arc: the tangent point (2, 5) plus R to the right
R_M = 30.0
ARC_START_M, ARC_END_M = 15.0, 15.0 + 5.0 * math.pi  # chainage of the tangent points
END = CENTRE + R_M * np.array([-math.cos(math.pi / 6), math.sin(math.pi / 6)])  # heading 60 deg


def hand_road(point: Any) -> tuple[float, float]:
    """(s, d) of a mine point on the bend of ``BEND_CENTRE_LINE``, from the three pieces worked by
    hand (the nearest foot that falls within its piece; docs/model.md's definitions)."""
    x, y = float(point[0]), float(point[1])
    feet: list[tuple[float, float]] = []
    if y <= 5.0:  # the first tangent and the roadway behind the start: north along x = 2
        feet.append((y + 10.0, 2.0 - x))
    phi = math.atan2(y - 5.0, 32.0 - x)  # turned from the tangent point, clockwise
    if 0.0 <= phi <= math.pi / 6:
        feet.append((ARC_START_M + R_M * phi, math.hypot(x - 32.0, y - 5.0) - R_M))
    u = np.array([math.cos(math.pi / 3), math.sin(math.pi / 3)])
    rel = np.array([x, y]) - END
    if rel @ u >= 0.0:  # the last tangent (and the line on past it)
        feet.append((ARC_END_M + float(rel @ u), float(rel[1] * u[0] - rel[0] * u[1])))
    return min(feet, key=lambda sd: abs(sd[1]))


def hand_pose(s: float) -> tuple[float, float, float]:
    """The centre line's point and tangent heading [deg] at chainage ``s``, by hand."""
    if s <= ARC_START_M:
        return 2.0, s - 10.0, 90.0
    if s <= ARC_END_M:
        phi = (s - ARC_START_M) / R_M
        return 32.0 - R_M * math.cos(phi), 5.0 + R_M * math.sin(phi), 90.0 - math.degrees(phi)
    t = s - ARC_END_M
    return END[0] + t * math.cos(math.pi / 3), END[1] + t * math.sin(math.pi / 3), 60.0


def test_the_hand_geometry_is_the_bend() -> None:
    """The oracle against the planner's own roadway at a few points (both must agree)."""
    road = plan_request_to_planner(PlanRequestModel.model_validate(BEND_BODY)).roadway
    for s, d in [(-3.0, 1.0), (12.0, -2.0), (20.0, 2.5), (25.0, -1.0), (40.0, 2.0), (60.0, 0.0)]:
        p = road.to_mine(np.array([s, d]))
        assert hand_road(p) == pytest.approx((s, d), abs=1e-9)
        x, y, h = hand_pose(s)
        assert road.pose_to_mine(np.array([s, 0.0, 0.0])) == pytest.approx(
            [x, y, math.radians(h)], abs=1e-9
        )


# --- a plan on the bend --------------------------------------------------------------------------


async def test_a_plan_on_a_bend_with_a_zone_has_the_metrics_and_the_corridor(
    client: AsyncRoadheaderClient,
) -> None:
    response = await raw(client).post("/v1/plans", json=BEND_BODY)
    assert response.status_code == 200, response.text
    data = response.json()
    assert set(data["metrics"]) == WIRE_METRIC_KEYS
    swept = shapely.geometry.shape(data["swept_region"])
    zone = shapely.Polygon(AWAY_ZONE["polygon"]["coordinates"][0])
    clearance = data["metrics"]["keep_out_clearance_m"]
    # the planner's own distance once it reports it (null until then: the zone is validated)
    assert clearance is None or clearance == pytest.approx(swept.distance(zone), abs=1e-6)
    assert swept.distance(zone) > 1.0

    # the transition ends on the bend's centre line, tangent to it, within the tolerances
    n = data["metrics"]["transition_steps"]
    last = data["steps"][n - 1]["pose"]
    s_end, d_end = hand_road((last["x_m"], last["y_m"]))
    assert abs(d_end) <= 0.01 + 1e-6
    assert abs(last["heading_deg"] - hand_pose(s_end)[2]) <= 0.2 + 1e-6
    assert s_end > ARC_START_M  # the plan reaches round the bend

    corridor = data["corridor"]
    lo, hi = corridor["chainage_from_m"], corridor["chainage_to_m"]
    s_swept = [hand_road(p)[0] for p in shapely.get_coordinates(swept)]
    assert lo % 5.0 == 0.0 and hi % 5.0 == 0.0
    assert lo <= min(s_swept) - 5.0 and hi >= max(s_swept) + 5.0
    assert lo > min(s_swept) - 10.0 and hi < max(s_swept) + 10.0
    for key, d in (("centre_line", 0.0), ("left_edge", 2.5), ("right_edge", -2.5)):
        line = corridor[key]
        assert line["type"] == "LineString"
        points = line["coordinates"]
        assert len(points) > 10, key  # chords of the curve, not its two ends
        sd = np.array([hand_road(p) for p in points])
        assert sd[:, 1] == pytest.approx(d, abs=1e-9), key  # every vertex on the offset curve
        assert sd[0, 0] == pytest.approx(lo, abs=1e-9) and sd[-1, 0] == pytest.approx(hi, abs=1e-9)
        assert np.all(np.diff(sd[:, 0]) > 0.0), key
    ticks = corridor["chainage_ticks"]
    assert [t["chainage_m"] for t in ticks] == pytest.approx(list(np.arange(lo, hi + 1.0, 5.0)))
    for t in ticks:
        x, y, h = hand_pose(t["chainage_m"])
        assert (t["point"]["x_m"], t["point"]["y_m"]) == pytest.approx((x, y), abs=1e-9)
        assert t["heading_deg"] == pytest.approx(h, abs=1e-9)


async def test_the_straight_form_and_a_straight_centre_line_give_the_same_plan(
    client: AsyncRoadheaderClient,
) -> None:
    """One line element (or two) is the straight roadway: the same controls, to 1e-9."""
    straight = await client.plan(PLAN_BODY)
    one_line = await client.plan(
        {
            "start": WORKED_START,
            "roadway": {
                "centre_line": {
                    "start": {"x_m": 2.0, "y_m": 0.0},
                    "heading_deg": 90.0,
                    "elements": [{"kind": "line", "length_m": 100.0}],
                }
            },
        }
    )
    # a roadway at 30 deg through (10, 5): the start 1.2 m left of chainage 3 m, 5 deg off it
    h = math.radians(30.0)
    sx = 10.0 + 3.0 * math.cos(h) - 1.2 * math.sin(h)
    sy = 5.0 + 3.0 * math.sin(h) + 1.2 * math.cos(h)
    start = {"x_m": sx, "y_m": sy, "heading_deg": 35.0}
    tilted = await client.plan(
        {"start": start, "roadway": {"point": {"x_m": 10.0, "y_m": 5.0}, "heading_deg": 30.0}}
    )
    two_lines = await client.plan(
        {
            "start": start,
            "roadway": {
                "centre_line": {
                    "start": {"x_m": 10.0, "y_m": 5.0},
                    "heading_deg": 30.0,
                    "elements": [
                        {"kind": "line", "length_m": 12.0},
                        {"kind": "line", "length_m": 30.0},
                    ],
                }
            },
        }
    )
    for a, b in ((straight, one_line), (tilted, two_lines)):
        assert len(a.steps) == len(b.steps)
        assert [s.section for s in a.steps] == [s.section for s in b.steps]
        for sa, sb in zip(a.steps, b.steps, strict=True):
            assert sb.v_m_per_step == pytest.approx(sa.v_m_per_step, abs=1e-9)
            assert sb.turn_deg_per_step == pytest.approx(sa.turn_deg_per_step, abs=1e-9)
        assert b.metrics.derived_area_m2 == pytest.approx(a.metrics.derived_area_m2, abs=1e-9)
        assert b.metrics.keep_out_clearance_m is None
        assert a.corridor is not None and b.corridor is not None
        assert b.corridor.left_edge == a.corridor.left_edge
    # the straight form's answer is what it was: no centre line or zones in its plan id's input
    dump = json.loads(PlanRequestModel.model_validate(PLAN_BODY).model_dump_json())
    assert "centre_line" not in dump["roadway"] and "keep_out" not in dump


# --- validation ----------------------------------------------------------------------------------


def _bend(**changes: Any) -> dict[str, Any]:
    """``BEND_BODY`` with dotted paths set (``"roadway.centre_line.elements.1.radius_m"``), or
    removed when the value is ``...``."""
    body = copy.deepcopy(BEND_BODY)
    for path, value in changes.items():
        *parents, leaf = path.split(".")
        node: Any = body
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
        if value is ...:
            del node[int(leaf) if isinstance(node, list) else leaf]
        elif isinstance(node, list):
            node[int(leaf)] = value
        else:
            node[leaf] = value
    return body


ELEMENTS = "roadway.centre_line.elements"
_ARC_5M = {"kind": "arc", "length_m": 5.0, "radius_m": 30.0, "direction": "right"}
RING = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]


def _zone(name: str, ring: list[list[float]], *holes: list[list[float]]) -> dict[str, Any]:
    return {"name": name, "polygon": {"type": "Polygon", "coordinates": [ring, *holes]}}


INVALID = [
    # the schema: each number finite and positive, the kinds and directions named
    ({f"{ELEMENTS}.1.radius_m": -30.0}, f"{ELEMENTS}.1.radius_m", "greater than 0"),
    ({f"{ELEMENTS}.0.length_m": 0.0}, f"{ELEMENTS}.0.length_m", "greater than 0"),
    ({f"{ELEMENTS}.2.length_m": math.inf}, f"{ELEMENTS}.2.length_m", "finite"),
    ({f"{ELEMENTS}.1.radius_m": "30"}, f"{ELEMENTS}.1.radius_m", "valid number"),
    ({f"{ELEMENTS}.1.kind": "spiral"}, f"{ELEMENTS}.1", "'line', 'arc'"),
    ({f"{ELEMENTS}.1.kind": ...}, f"{ELEMENTS}.1", "discriminator 'kind'"),
    ({f"{ELEMENTS}.1.direction": "up"}, f"{ELEMENTS}.1.direction", "'left' or 'right'"),
    ({f"{ELEMENTS}.0.radius_m": 30.0}, f"{ELEMENTS}.0.radius_m", "Extra inputs"),
    ({ELEMENTS: []}, ELEMENTS, "at least 1"),
    ({"roadway.centre_line.heading_deg": ...}, "roadway.centre_line.heading_deg", "required"),
    # the rules between fields
    ({f"{ELEMENTS}.1.radius_m": 12.0}, f"{ELEMENTS}.1.radius_m", "limits.max_turn_deg_per_step"),
    ({f"{ELEMENTS}.1.length_m": 200.0}, f"{ELEMENTS}.1.length_m", "full circle"),
    ({"roadway.point": {"x_m": 2.0, "y_m": 0.0}}, "roadway.point", "centre_line"),
    ({"roadway.heading_deg": 90.0}, "roadway.heading_deg", "centre_line"),
    ({"roadway.width_m": 62.0}, "roadway.width_m", "smallest radius"),
    ({ELEMENTS: [*BEND_CENTRE_LINE["elements"][:1], _ARC_5M]}, ELEMENTS, "plan's reach"),
    ({"start": {"x_m": -6.0, "y_m": 0.0, "heading_deg": 90.0}}, "start", "corridor"),
    ({"start": {"x_m": 2.0, "y_m": -25.0, "heading_deg": 90.0}}, "start", "machine length"),
    # keep-out zones
    ({"keep_out": [_zone("pit", RING, RING)]}, "keep_out.0.polygon.coordinates", "no holes"),
    ({"keep_out.0.polygon.type": "MultiPolygon"}, "keep_out.0.polygon.type", "'Polygon'"),
    (
        {"keep_out.0.polygon.coordinates": [[[0, 0], [1], [1, 1]]]},
        "keep_out.0.polygon.coordinates.0.1",
        "at least 2",
    ),
    ({"keep_out.0.name": "  "}, "keep_out.0.name", "pattern"),
    (
        {"keep_out": [AWAY_ZONE, _zone("bow tie", [[0, 0], [2, 2], [2, 0], [0, 2]])]},
        "keep_out.1.polygon",
        "simple polygon",
    ),
    ({"keep_out": [AWAY_ZONE, _zone("line", [[0, 0], [1, 1], [2, 2]])]}, "keep_out.1.polygon", ""),
    ({"keep_out": [AWAY_ZONE, AWAY_ZONE]}, "keep_out.1.name", "unique"),
]


@pytest.mark.parametrize(("changes", "field", "message"), INVALID)
async def test_each_validation_error_names_its_field(
    client: AsyncRoadheaderClient, changes: dict[str, Any], field: str, message: str
) -> None:
    body = _bend(**changes)
    response = await raw(client).post(
        "/v1/plans", content=json.dumps(body), headers={"content-type": "application/json"}
    )
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    problem = response.json()
    assert problem["type"] == PROBLEM_BASE + "invalid-input"
    errors = {e["field"]: e["message"] for e in problem["errors"]}
    assert field in errors, problem
    assert message in errors[field], problem


async def test_a_nested_plan_request_names_its_fields_under_its_prefix(
    client: AsyncRoadheaderClient,
) -> None:
    bad = _bend(**{f"{ELEMENTS}.1.radius_m": 12.0})
    with pytest.raises(ProblemError) as info:
        await client.create_session({"plan_request": bad})
    assert info.value.fields == [f"plan_request.{ELEMENTS}.1.radius_m"]
    variants = [{"name": "ok"}, {"name": "tight", "roadway": bad["roadway"]}]
    with pytest.raises(ProblemError) as info:
        await client.compare({"base": BEND_BODY, "variants": variants})
    assert info.value.fields == [f"variants.1.{ELEMENTS}.1.radius_m"]
    zones = [AWAY_ZONE, _zone("bow tie", [[0, 0], [2, 2], [2, 0], [0, 2]])]
    with pytest.raises(ProblemError) as info:
        await client.compare({"base": PLAN_BODY, "variants": [{"name": "z", "keep_out": zones}]})
    assert info.value.fields == ["variants.0.keep_out.1.polygon"]


def test_an_infeasible_plan_names_the_zone_as_the_wire_does() -> None:
    """The planner's ``keep_out[0]`` is ``keep_out.0`` on the wire, as every other index is."""
    blocking = (Relaxation("keep_out[0]", None, None, "", "zone 'old working' blocks the plan"),)
    exc = PlanInfeasible("no plan meets the requirements", blocking)
    problem = planner_problem(None, exc)
    assert problem.blocking is not None
    assert [b.requirement for b in problem.blocking] == ["keep_out.0"]
    nested = planner_problem(None, prefixed(exc, "plan_request."))
    assert nested.blocking is not None
    assert [b.requirement for b in nested.blocking] == ["plan_request.keep_out.0"]


# --- sessions and comparisons --------------------------------------------------------------------


async def test_a_session_on_a_bend_stores_its_request_as_given(
    client: AsyncRoadheaderClient,
) -> None:
    body = {"plan_request": {**BEND_BODY, "limits": {"max_steps": 20}}}
    created = await client.create_session(body)
    assert created.status == "executing"
    assert created.plan.corridor is not None
    assert len(created.plan.corridor.left_edge.coordinates) > 2
    session = await client.get_session(created.session_id)
    assert session.plan == created.plan
    # what the store keeps reads back as the same request: one roadway form, the zone
    model = SessionCreateModel.model_validate(body)
    again = SessionCreateModel.model_validate_json(model.model_dump_json())
    assert again == model
    dump = json.loads(model.model_dump_json())["plan_request"]
    assert set(dump["roadway"]) == {"centre_line", "width_m"}
    assert dump["keep_out"] == [AWAY_ZONE]


async def test_compare_variants_switch_between_the_roadway_forms(
    client: AsyncRoadheaderClient,
) -> None:
    out = await client.compare(
        {
            "base": PLAN_BODY,
            "variants": [
                {"name": "straight"},
                {"name": "bend", "roadway": {"centre_line": BEND_CENTRE_LINE}},
                {"name": "bend and zone", "roadway": BEND_ROADWAY, "keep_out": [AWAY_ZONE]},
            ],
        }
    )
    straight, bend, zoned = out.rows
    assert straight.plan is not None and bend.plan is not None and zoned.plan is not None
    assert straight.plan.corridor is not None and bend.plan.corridor is not None
    assert len(straight.plan.corridor.left_edge.coordinates) == 2
    assert len(bend.plan.corridor.left_edge.coordinates) > 2
    assert straight.metrics is not None and straight.metrics.keep_out_clearance_m is None
    assert bend.plan.metrics == bend.metrics
    # the bend's plan differs from the straight one once the line turns
    assert [s.turn_deg_per_step for s in bend.plan.steps] != [
        s.turn_deg_per_step for s in straight.plan.steps
    ]
