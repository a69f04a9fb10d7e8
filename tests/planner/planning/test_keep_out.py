"""Keep-out zones: no plan's swept region enters one, the clearance metric is shapely's distance,
a zone where today's plan cuts changes the plan or is named as blocking, a zone out of reach
changes nothing to the bit, and the NLP's model of a zone is conservative.

The swept region is checked against an independent oracle: the union of the footprints at 40
sub-poses per step of the closed-form unicycle arcs (tests/oracle.py), no code of ``planner``'s
geometry. It misses only the thin scallops beside each corner's path between sub-poses (under a
millimetre at that density), so a plan whose oracle region enters a zone certainly does.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.errors import PlanInfeasible, Relaxation
from planner.model.keep_out import KeepOutZone
from planner.model.plan import Plan
from planner.model.problem import Limits, PlanRequest
from planner.model.roadway import Roadway
from planner.planning import candidates
from planner.planning.candidates import KEEP_OUT_TOL_M, nlp_frame, violations
from planner.planning.nlp import CorrectionNLP, Variant
from planner.planning.search import ZONE_FREE_GUESS, plan, solvers_for
from planner.planning.zones import (
    GATE_SHIFT_M,
    ROW_EPS_M,
    ZONE_BLOCK,
    ZONE_SLOTS,
    CaZones,
    RoadFrame,
    zone_model,
)
from tests.common import request, request_in_road_frame
from tests.oracle import check_plan, exact_arc, relaxed

ORACLE_SAMPLES_PER_STEP = 40
"""Sub-poses per step of the oracle's footprint union."""
CLEARANCE_TOL_M = 2e-3
"""The oracle's region and the planner's differ by under a millimetre: the oracle misses the
scallops between its footprints, the planner's chords miss the corners' arcs."""

WORKED = request()
"""The worked example: its plan swings the rear out to d = 3.13 m at chainage -4.8 to 5.5."""


# --- scenario factories ------------------------------------------------------------------------


def road_box(
    roadway: Roadway, s_lo: float, s_hi: float, d_lo: float, d_hi: float, name: str = "zone"
) -> KeepOutZone:
    """The zone ``s_lo <= s <= s_hi``, ``d_lo <= d <= d_hi`` of the roadway frame (edges along
    the line sampled every 0.5 m, so that it follows a bend)."""
    s = np.linspace(s_lo, s_hi, max(2, math.ceil((s_hi - s_lo) / 0.5) + 1))
    ring = np.concatenate(
        [np.stack([s, np.full_like(s, d_lo)], 1), np.stack([s[::-1], np.full_like(s, d_hi)], 1)]
    )
    return KeepOutZone(name, tuple((float(x), float(y)) for x, y in roadway.to_mine(ring)))


def with_zones(req: PlanRequest, *zones: KeepOutZone) -> PlanRequest:
    return replace(req, keep_out=tuple(zones))


# --- the independent oracle --------------------------------------------------------------------


def oracle_region(p: Plan) -> shapely.Geometry:
    """Union of the footprints at ORACLE_SAMPLES_PER_STEP sub-poses of every closed-form arc."""
    req, veh = p.request, p.request.vehicle
    frac = np.linspace(0.0, 1.0, ORACLE_SAMPLES_PER_STEP + 1)
    poses = [np.array([req.start.as_tuple()])]
    for v, w in zip(p.v, p.omega, strict=True):
        x, y, th = poses[-1][-1]
        poses.append(np.stack(exact_arc(x, y, th, v * frac[1:], w * frac[1:]), axis=-1))
    x, y, th = np.concatenate(poses).T
    c, s = np.cos(th), np.sin(th)
    front, rear, hw = veh.reference_from_front_m, veh.rear_from_reference_m, veh.width_m / 2.0
    corners = [
        np.stack([x + t * c - n * s, y + t * s + n * c], axis=-1)
        for t, n in ((front, hw), (-rear, hw), (-rear, -hw), (front, -hw))
    ]
    return shapely.union_all(shapely.polygons(np.stack(corners, axis=1)))


def assert_clears(p: Plan) -> None:
    """The plan's region, exact and oracle, meets no zone; the metric is shapely's distance."""
    zones = [z.polygon for z in p.request.keep_out]
    oracle = oracle_region(p)
    for i, zone in enumerate(zones):
        assert not p.swept_region.intersects(zone), i
        assert not oracle.intersects(zone), i
    exact = min(float(shapely.distance(p.swept_region, z)) for z in zones)
    assert p.metrics.keep_out_clearance_m == pytest.approx(exact, abs=1e-12)
    seen = min(float(shapely.distance(oracle, z)) for z in zones)
    assert p.metrics.keep_out_clearance_m >= KEEP_OUT_TOL_M
    assert seen == pytest.approx(p.metrics.keep_out_clearance_m, abs=CLEARANCE_TOL_M)


def by_name(exc: PlanInfeasible) -> dict[str, Relaxation]:
    return {b.requirement: b for b in exc.blocking}


@functools.cache
def free_plan(req: PlanRequest) -> Plan:
    return plan(req)


def without_zone(req: PlanRequest, i: int) -> PlanRequest:
    return replace(req, keep_out=req.keep_out[:i] + req.keep_out[i + 1 :])


# --- verification and the metric ---------------------------------------------------------------


def test_a_plan_entering_a_zone_is_rejected_naming_it() -> None:
    p = free_plan(WORKED)
    zone = road_box(WORKED.roadway, -3.0, 1.0, 3.0, 4.0, "old working")
    assert p.swept_region.intersects(zone.polygon)
    k = p.metrics.transition_steps
    broken = violations(with_zones(WORKED, zone), p.v[:k], p.omega[:k])
    area = shapely.intersection(p.swept_region, zone.polygon).area
    assert broken == [f'keep_out[0] "old working": the swept region enters it by {area:.4f} m^2']
    assert violations(WORKED, p.v[:k], p.omega[:k]) == []


def test_the_clearance_metric_is_the_distance_to_the_nearest_zone() -> None:
    near = road_box(WORKED.roadway, 8.0, 10.0, 3.5, 5.0, "near")
    far = road_box(WORKED.roadway, 2.0, 4.0, -6.0, -5.0, "far")
    p = plan(with_zones(WORKED, far, near))
    assert_clears(p)
    d_near = shapely.distance(p.swept_region, near.polygon)
    assert d_near < shapely.distance(p.swept_region, far.polygon)
    assert p.metrics.keep_out_clearance_m == pytest.approx(d_near, abs=1e-12)
    assert free_plan(WORKED).metrics.keep_out_clearance_m is None


# --- a zone where the plan cuts ----------------------------------------------------------------


CUT_ZONE = road_box(WORKED.roadway, -3.0, 1.0, 3.0, 5.0, "old working")
"""Beside the worked example's start, where its rear swings out to d = 3.13 m."""


def test_a_zone_where_the_plan_cuts_changes_the_plan() -> None:
    free = free_plan(WORKED)
    assert free.swept_region.intersects(CUT_ZONE.polygon)
    p = plan(with_zones(WORKED, CUT_ZONE))
    check_plan(p)
    assert_clears(p)
    assert p.solver.candidates[-1].guess == ZONE_FREE_GUESS
    # a plan of the request without the zone as well: the zone only took plans away
    k = p.metrics.transition_steps
    assert violations(WORKED, p.v[:k], p.omega[:k]) == []
    assert not np.array_equal(p.v, free.v) or not np.array_equal(p.omega, free.omega)


@pytest.mark.slow
def test_the_refined_plan_stays_clear_and_cuts_no_less_than_without_the_zone() -> None:
    """Quality "best": the exact-area refinement checks every step against the zone, and the
    refined plan cuts no less than the refined plan without the zone (for these two; a local
    search gives no such guarantee in general: docs/model.md, "Keep-out zones")."""
    best = replace(WORKED, quality="best")
    p = plan(with_zones(best, CUT_ZONE))
    check_plan(p)
    assert_clears(p)
    assert p.solver.refined
    assert p.metrics.derived_area_m2 >= plan(best).metrics.derived_area_m2


def test_a_zone_no_plan_can_clear_is_named_with_what_would_clear_it() -> None:
    """0.2 m closer to the line than CUT_ZONE: infeasible within 15 steps. The zone is named,
    and each named relaxation alone gives a plan that clears it (or, the zone's, the plan
    without it)."""
    zone = road_box(WORKED.roadway, -3.0, 1.0, 2.8, 5.0, "old working")
    req = with_zones(WORKED, zone)
    with pytest.raises(PlanInfeasible) as info:
        plan(req)
    exc = info.value
    names = by_name(exc)
    blocking = names["keep_out[0]"]
    assert (blocking.current, blocking.feasible_from, blocking.alone) == (True, False, True)
    assert blocking.message.startswith('keep_out[0] "old working": ')
    assert "feasible without it" in blocking.message
    assert exc.message.startswith("no plan meets the requirements: ")
    assert "limits.max_steps" in names
    for b in exc.blocking:
        if b.requirement == "keep_out[0]":
            check_plan(plan(without_zone(req, 0)))
        else:
            p = plan(relaxed(req, b))
            check_plan(p)
            assert_clears(p)


def test_a_zone_across_the_corridor_ahead_is_infeasible_and_named() -> None:
    wall = road_box(WORKED.roadway, 12.0, 14.0, -6.0, 6.0, "collapsed drive")
    with pytest.raises(PlanInfeasible) as info:
        plan(with_zones(WORKED, wall))
    names = by_name(info.value)
    assert names["keep_out[0]"].message.startswith('keep_out[0] "collapsed drive": ')
    steps = names["limits.max_steps"]
    assert steps.feasible_from is None  # no step count gets past a wall


def test_a_zone_across_the_follow_on_steps_names_how_many_fit() -> None:
    """A wall 15 m ahead: the transition cannot end early enough for five follow-on steps;
    with the number the diagnosis names, the plan stops short of the wall."""
    wall = road_box(WORKED.roadway, 15.0, 16.0, -3.0, 3.0, "collapsed drive")
    req = with_zones(WORKED, wall)
    with pytest.raises(PlanInfeasible) as info:
        plan(req)
    follow = by_name(info.value)["follow_on_steps"]
    assert follow.current == 5
    assert isinstance(follow.feasible_from, int) and 0 <= follow.feasible_from < 5
    assert follow.message.startswith(
        f"follow_on_steps 5: feasible with at most {follow.feasible_from} follow-on steps"
    )
    p = plan(replace(req, follow_on_steps=follow.feasible_from))
    check_plan(p)
    assert_clears(p)


def test_a_start_in_a_zone_is_infeasible_at_once() -> None:
    zone = road_box(WORKED.roadway, -2.0, 2.0, 2.0, 4.0, "services")
    with pytest.raises(PlanInfeasible) as info:
        plan(with_zones(WORKED, road_box(WORKED.roadway, 30, 31, 5, 6, "far"), zone))
    (only,) = info.value.blocking
    assert only.requirement == "keep_out[1]"
    assert only.message.startswith(
        'keep_out[1] "services": the machine\'s start footprint already enters it (by '
    )


def test_a_start_on_the_line_whose_follow_on_enters_a_zone_is_infeasible() -> None:
    on_line = request(2.0, 0.0, 90.0)
    zone = road_box(on_line.roadway, 6.0, 7.0, 1.0, 3.0, "pillar")
    with pytest.raises(PlanInfeasible) as info:
        plan(with_zones(on_line, zone))
    assert by_name(info.value)["keep_out[0]"].message.startswith(
        'keep_out[0] "pillar": the start is on the line and the follow-on steps'
    )


# --- zones that do not touch the plan ----------------------------------------------------------


def same_plan(a: Plan, b: Plan) -> bool:
    return (
        np.array_equal(a.v, b.v)
        and np.array_equal(a.omega, b.omega)
        and np.array_equal(a.poses, b.poses)
        and a.metrics.derived_area_m2 == b.metrics.derived_area_m2
        and a.swept_region.equals_exact(b.swept_region, 0.0)
    )


def test_a_zone_out_of_reach_leaves_the_plan_bit_identical(monkeypatch: pytest.MonkeyPatch) -> None:
    far = road_box(WORKED.roadway, 40.0, 45.0, 3.0, 6.0, "far ahead")
    req = with_zones(WORKED, far)
    assert nlp_frame(req).zones is None  # nothing a plan can reach: today's solvers
    used: set[str] = set()
    get = candidates.get_nlp

    def recording(steps: int, variant: Variant = "main") -> CorrectionNLP:
        used.add(variant)
        return get(steps, variant)

    monkeypatch.setattr(candidates, "get_nlp", recording)
    p = plan(req)
    assert used == {"main", "elastic"}
    assert same_plan(p, free_plan(WORKED))
    assert p.metrics.keep_out_clearance_m == shapely.distance(p.swept_region, far.polygon)


def test_a_zone_near_but_clear_of_the_plan_leaves_it_bit_identical() -> None:
    """Zones are added only when the plan without them enters one."""
    near = road_box(WORKED.roadway, 0.0, 6.0, -4.0, -2.6, "right-hand rib")
    req = with_zones(WORKED, near)
    assert nlp_frame(req).zones is not None
    p = plan(req)
    assert same_plan(p, free_plan(WORKED))
    assert_clears(p)


def test_the_same_request_with_zones_gives_the_same_plan() -> None:
    req = with_zones(WORKED, CUT_ZONE)
    assert same_plan(plan(req), plan(req))


# --- more zones, bends -------------------------------------------------------------------------


def test_more_zones_than_slots_are_merged_and_all_cleared() -> None:
    road = WORKED.roadway
    zones = [road_box(road, s, s + 1.5, 3.05, 4.0, f"left {s}") for s in (-4.0, -1.0, 8.0)]
    zones += [road_box(road, s, s + 1.5, -4.0, -2.6, f"right {s}") for s in (2.0, 6.0, 10.0)]
    req = with_zones(WORKED, *zones)
    model = nlp_frame(req).zones
    assert model is not None and len(model.slots) == ZONE_SLOTS
    assert sorted(i for slot in model.slots for i in slot.zones) == list(range(6))
    p = plan(req)
    check_plan(p)
    assert_clears(p)


BEND = Roadway.from_centre_line(
    CentreLine(
        2.0,
        0.0,
        math.radians(90.0),
        (
            LineElement(8.0),
            ArcElement(30.0 * math.radians(30.0), 30.0, "left"),
            LineElement(40.0),
        ),
    ),
    5.0,
)
"""8 m straight, then 30 deg left on a 30 m radius: the plan's reach lies mostly on the arc."""


@pytest.mark.parametrize(
    ("s_lo", "s_hi", "d_lo", "d_hi"),
    [(-3.0, 1.0, 3.0, 4.0), (8.0, 14.0, -4.0, -2.1), (6.0, 12.0, 2.9, 4.0)],
    ids=["beside-the-start", "outside-of-the-bend", "inside-of-the-bend"],
)
def test_zones_on_a_roadway_with_bends(s_lo: float, s_hi: float, d_lo: float, d_hi: float) -> None:
    base = request_in_road_frame(0.0, 1.2, 5.0, roadway=BEND)
    zone = road_box(BEND, s_lo, s_hi, d_lo, d_hi, "bend zone")
    req = with_zones(base, zone)
    assert nlp_frame(req).variant("main") == "main-bend-zones"
    try:
        p = plan(req)
    except PlanInfeasible as exc:
        assert "keep_out[0]" in by_name(exc)
    else:  # (the oracle's check_plan knows straight roadways only)
        k = p.metrics.transition_steps
        assert violations(req, p.v[:k], p.omega[:k]) == []
        assert_clears(p)


def test_the_zone_solvers_are_listed_for_warm_up() -> None:
    assert solvers_for(15, zones=True) == (
        (10, "main-zones"),
        (15, "elastic-zones"),
        (15, "main-zones"),
        (22, "elastic-zones"),
        (30, "elastic-zones"),
        (35, "elastic-zones"),
        (40, "elastic-zones"),
    )
    assert {v for _, v in solvers_for(15, bend=True, zones=True)} == {
        "main-bend-zones",
        "elastic-bend-zones",
    }


# --- the NLP's model of a zone -----------------------------------------------------------------


def test_a_zone_is_a_strip_of_the_nlp_frame() -> None:
    """Hand values: a box 2.9..4 m left of the line (mine x from -2 to -0.9), chainage 2..8 m,
    seen from the worked example (s = 0, left: no mirror) and from its mirror image."""
    zone = KeepOutZone("box", ((-2.0, 2.0), (-0.9, 2.0), (-0.9, 8.0), (-2.0, 8.0)))
    model = zone_model(with_zones(WORKED, zone), 0.0, 1.0, 0.8, 3)
    assert model is not None
    (slot,) = model.slots
    assert (slot.s_lo, slot.s_hi, slot.side) == pytest.approx((2.0, 8.0, 1.0))
    assert slot.limit == pytest.approx(2.9)
    assert not slot.follow_on  # 2.9 m is beyond the follow-on's reach (1.4 m + margins)
    assert model.follow_on_length_m == pytest.approx(5 * 0.8)
    mirrored = zone_model(with_zones(WORKED, zone), 0.0, -1.0, 0.8, 3)
    assert mirrored is not None and mirrored.slots[0].side == -1.0
    far = KeepOutZone("far", ((-60.0, 2.0), (-50.0, 2.0), (-50.0, 8.0), (-60.0, 8.0)))
    assert zone_model(with_zones(WORKED, far), 0.0, 1.0, 0.8, 3) is None
    vector = model.vector()
    assert vector.shape == (ZONE_BLOCK,)
    assert vector[1 + 8 :].tolist()[:4] == [1e4] * 4  # the unused slots lie far ahead


def _pose_rows(
    pose: tuple[float, float, float], zone: KeepOutZone
) -> tuple[np.ndarray, float, float]:
    """The zone rows of one sub-pose of the worked example's vehicle in a frame that is the
    NLP's, the roadway's and the mine's at once (line y = 0 along +x, start at the origin):
    the rows, their bound and the zone's widening [m]."""
    veh = WORKED.vehicle
    road = Roadway(0.0, 0.0, 0.0, 5.0)
    start = replace(WORKED.start, x_m=0.0, y_m=1.0, heading_rad=0.0)
    model = zone_model(
        replace(WORKED, roadway=road, start=start, keep_out=(zone,)), 0.0, 1.0, 0.8, 3
    )
    assert model is not None
    sym_pose, body, block = ca.SX.sym("pose", 3), ca.SX.sym("body", 3), ca.SX.sym("p", ZONE_BLOCK)
    zones = CaZones(block, False, 3)
    rows = zones.pose_rows(
        (sym_pose[0], sym_pose[1], sym_pose[2]), (body[0], body[1], body[2]), RoadFrame(None)
    )
    f = ca.Function("rows", [sym_pose, body, block], [ca.vertcat(*rows[0])])
    size = [veh.reference_from_front_m, veh.rear_from_reference_m, veh.width_m / 2.0]
    values = np.asarray(f(list(pose), size, model.vector())).ravel()
    return values, ROW_EPS_M + zones.fold_shift, model.expand_m


def _footprint(pose: tuple[float, float, float]) -> shapely.Polygon:
    veh = WORKED.vehicle
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    front, rear, hw = veh.reference_from_front_m, veh.rear_from_reference_m, veh.width_m / 2.0
    corners = ((front, hw), (-rear, hw), (-rear, -hw), (front, -hw))
    return shapely.Polygon([(x + t * c - n * s, y + t * s + n * c) for t, n in corners])


poses = st.tuples(
    st.floats(-8.0, 8.0), st.floats(-1.5, 2.5), st.floats(-10.0, 10.0).map(math.radians)
)
left_zones = st.builds(
    lambda s_lo, length, limit: KeepOutZone(
        "z", ((s_lo, limit), (s_lo + length, limit), (s_lo + length, 9.0), (s_lo, 9.0))
    ),
    st.floats(-6.0, 6.0),
    st.floats(0.05, 6.0),
    st.floats(1.5, 4.0),
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(pose=poses, zone=left_zones)
def test_a_pose_the_rows_allow_does_not_meet_the_zone(
    pose: tuple[float, float, float], zone: KeepOutZone
) -> None:
    """The model is conservative (a straight roadway): whenever every row of a sub-pose is
    within its bound, the body's footprint there misses the zone, checked with shapely."""
    rows, bound, _ = _pose_rows(pose, zone)
    if np.all(rows <= bound):
        assert not _footprint(pose).intersects(zone.polygon)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(pose=poses, zone=left_zones)
def test_the_rows_allow_a_pose_well_clear_of_the_zone(
    pose: tuple[float, float, float], zone: KeepOutZone
) -> None:
    """...and not by more than its margins: a footprint 3 cm below the zone's edge, or clear of
    its chainage interval by the widening and the gate, satisfies every row."""
    rows, bound, expand = _pose_rows(pose, zone)
    x0, _, x1, y1 = _footprint(pose).bounds
    z0, _, z1, _ = zone.polygon.bounds
    edge = zone.polygon.bounds[1]
    beside = y1 <= edge - 0.03
    apart = x1 < z0 - expand - 2.0 * GATE_SHIFT_M or x0 > z1 + expand + 2.0 * GATE_SHIFT_M
    if beside or apart:
        assert np.all(rows <= bound), rows


# --- every returned plan clears every zone -----------------------------------------------------


@settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
@given(
    d=st.floats(0.7, 1.5),
    away_deg=st.floats(0.0, 6.0),
    mirror=st.booleans(),
    gap=st.floats(0.02, 0.4),
    s_lo=st.floats(-7.0, 8.0),
    length=st.floats(0.5, 8.0),
    other_side=st.booleans(),
)
def test_every_returned_plan_clears_every_zone(
    d: float,
    away_deg: float,
    mirror: bool,
    gap: float,
    s_lo: float,
    length: float,
    other_side: bool,
) -> None:
    """Zones beside the corridor where plans cut: one a gap outside the start footprint on its
    side (behind it, beside it or ahead), sometimes one on the other side of the corridor too.
    Every plan clears every zone; an infeasible request names what blocks it."""
    side = -1.0 if mirror else 1.0
    base = request_in_road_frame(0.0, side * d, side * away_deg)
    road = base.roadway
    # how far out the start footprint reaches over the zone's chainage
    start = _footprint(base.start.as_tuple()).intersection(road.band(s_lo, s_lo + length, -9, 9))
    sd = road.to_road(shapely.get_coordinates(start)) if not start.is_empty else np.zeros((1, 2))
    inner = max(float(np.max(side * sd[:, 1])), road.half_width_m) + gap
    lo, hi = sorted((side * inner, side * (inner + 2.0)))
    zones = [road_box(road, s_lo, s_lo + length, lo, hi, "beside")]
    if other_side:
        lo, hi = sorted((-side * 2.6, -side * 4.0))
        zones.append(road_box(road, s_lo + 4.0, s_lo + 8.0, lo, hi, "across"))
    req = with_zones(base, *zones)
    try:
        p = plan(req)
    except PlanInfeasible as exc:
        assert exc.blocking
        return
    check_plan(p)
    assert_clears(p)


def test_a_request_limits_steps_with_zones_too() -> None:
    """A short step limit with a zone: the zone solvers at that count."""
    req = with_zones(replace(WORKED, limits=Limits(max_steps=12)), CUT_ZONE)
    try:
        p = plan(req)
    except PlanInfeasible as exc:
        assert exc.blocking
    else:
        check_plan(p)
        assert_clears(p)
