"""Plans on a roadway with bends against the independent oracle (tests/oracle.py).

The oracle finds (s, d) on a bend from the centre line's data alone (``OracleLine``: its own
closed-form elements, dense samples, bisection of the foot condition), so every plan here is
checked without ``planner``'s centre-line code: limits, poses, terminal conditions against the
curved line, the head's side of it, and the follow-on steps turning with it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.plan import Plan
from planner.model.problem import Limits, PlanRequest, Pose, Requirements
from planner.model.roadway import Roadway
from planner.planning import nlp
from planner.planning.candidates import CandidateSearch, violations
from planner.planning.search import plan
from tests.common import OFF_LINE_STARTS, ON_LINE_STARTS, request, request_in_road_frame
from tests.oracle import (
    ROAD_TOL_M,
    check_plan,
    follow_on_bounds,
    heading_error,
    oracle_line,
    road_coords,
)

TANGENT_POINT_M = 8.0
"""Chainage where the arc begins [m]."""
ARC_M = 30.0
"""Arc length [m]: long enough that no 5-step follow-on from a start on the arc leaves it."""


def line_arc_line(hand: str, radius_m: float = 30.0) -> Roadway:
    """The default roadway's first 8 m (x = 2, north), an arc, then 40 m of tangent."""
    elements = (
        LineElement(TANGENT_POINT_M),
        ArcElement(ARC_M, radius_m, hand),  # type: ignore[arg-type]
        LineElement(40.0),
    )
    return Roadway.from_centre_line(CentreLine(2.0, 0.0, math.pi / 2, elements))


RIGHT, LEFT = line_arc_line("right"), line_arc_line("left")

STARTS = [
    # (s [m], d [m], heading against the tangent [deg]); the head points away from the line
    (TANGENT_POINT_M - 6.0, 1.2, 5.0),  # before the tangent point, left
    (TANGENT_POINT_M - 6.0, -1.3, -4.0),  # ... right
    (TANGENT_POINT_M, 1.2, 5.0),  # at it
    (TANGENT_POINT_M, -1.3, -4.0),
    (TANGENT_POINT_M + 6.0, 1.2, 5.0),  # after it, on the arc
    (TANGENT_POINT_M + 6.0, -1.3, -4.0),
    (TANGENT_POINT_M + 3.0, 0.3, 1.0),  # near the line, footprint inside the corridor
]


# --- the oracle's roadway frame -----------------------------------------------------------------


def test_oracle_line_on_a_circle_by_hand() -> None:
    # a left arc of radius 30 m from the origin heading +x has its centre at (0, 30): a point at
    # radius 28 and angle phi from the start has s = 30 phi and d = +2 (toward the centre); the
    # right arc's mirror image has d = -2 at radius 28
    for hand, sign in (("left", 1.0), ("right", -1.0)):
        road = Roadway.from_centre_line(CentreLine(0.0, 0.0, 0.0, (ArcElement(40.0, 30.0, hand),)))
        phi = np.array([0.05, 0.5, 1.0, 1.3])
        x, y = 28.0 * np.sin(phi), sign * (30.0 - 28.0 * np.cos(phi))
        s, d = road_coords(road, x, y)
        np.testing.assert_allclose(s, 30.0 * phi, atol=ROAD_TOL_M)
        np.testing.assert_allclose(d, 2.0 * sign, atol=ROAD_TOL_M)
        th = heading_error(road, sign * float(phi[1]) + 0.1, float(s[1]))
        assert th == pytest.approx(0.1, abs=1e-12)
        # past the end the line runs on straight along the end tangent (heading 4/3 rad)
        end = 40.0 / 30.0
        ex, ey = 30.0 * math.sin(end), sign * 30.0 * (1.0 - math.cos(end))
        px = ex + 5.0 * math.cos(end) - sign * 1.5 * math.sin(end)
        py = ey + sign * 5.0 * math.sin(end) + 1.5 * math.cos(end)
        s_end, d_end = road_coords(road, np.array([px]), np.array([py]))
        assert float(s_end[0]) == pytest.approx(45.0, abs=ROAD_TOL_M)
        assert float(d_end[0]) == pytest.approx(1.5, abs=ROAD_TOL_M)


@pytest.mark.parametrize("road", [RIGHT, LEFT], ids=["right", "left"])
def test_oracle_line_agrees_with_the_roadway_frame(road: Roadway) -> None:
    """Two independent ways to (s, d): the oracle's samples and bisection, and the roadway's
    closed-form projection, within ``ROAD_TOL_M`` for |d| up to half the radius."""
    rng = np.random.default_rng(3)
    s = rng.uniform(-20.0, 90.0, 4000)
    d = rng.uniform(-15.0, 15.0, 4000)
    points = road.to_mine(np.stack([s, d], axis=-1))
    so, do = road_coords(road, points[:, 0], points[:, 1])
    np.testing.assert_allclose(so, s, rtol=0.0, atol=ROAD_TOL_M)
    np.testing.assert_allclose(do, d, rtol=0.0, atol=ROAD_TOL_M)
    tangent = np.array([oracle_line(road).tangent(float(c)) for c in s[:50]])
    np.testing.assert_allclose(tangent, road.tangent_heading_at(s[:50]), rtol=0.0, atol=1e-12)


# --- plans from before, at and after the tangent point ------------------------------------------


@pytest.mark.parametrize("road", [RIGHT, LEFT], ids=["right", "left"])
@pytest.mark.parametrize("start", STARTS, ids=lambda s: f"s{s[0]:g}_d{s[1]:g}")
def test_every_plan_on_a_bend_passes_the_oracle(road: Roadway, start: tuple) -> None:
    req = request_in_road_frame(*start, roadway=road)
    p = plan(req)
    resim = check_plan(p)
    assert p.solver.candidates  # a solve, not the on-line shortcut
    s_end, d_end, _ = resim.road_end
    # the transition ends against the curved line, not the straight one through the start
    assert abs(d_end) <= req.requirements.terminal_lateral_tol_m + 1e-6
    if s_end > TANGENT_POINT_M + 1.0:
        straight_d = 2.0 - resim.poses[resim.n_transition, 0]  # d against the first tangent
        assert abs(straight_d - d_end) > 0.01


@pytest.mark.parametrize(
    ("road", "start"),
    [(RIGHT, STARTS[0]), (LEFT, STARTS[3])],
    ids=["right-outside", "left-inside"],
)
def test_the_head_keeps_its_side_of_a_bend(road: Roadway, start: tuple) -> None:
    """The paper's trajectory 2 round a bend: the oracle samples the head 50 times a step."""
    req = request_in_road_frame(
        *start,
        roadway=road,
        limits=Limits(max_steps=40),
        requirements=Requirements(head_may_cross_centre_line=False),
    )
    resim = check_plan(plan(req))
    assert resim.head_clearance_m >= 0.0


@pytest.mark.parametrize("road", [RIGHT, LEFT], ids=["right", "left"])
def test_a_final_chainage_bound_holds_on_a_bend(road: Roadway) -> None:
    s0 = TANGENT_POINT_M - 6.0
    req = request_in_road_frame(
        s0, 1.2, 5.0, roadway=road, requirements=Requirements(final_along_max_m=s0 + 9.0)
    )
    resim = check_plan(plan(req))
    assert resim.road_end[0] <= s0 + 9.0 + 1e-6


def test_the_oracle_catches_a_follow_on_that_drives_straight_on_past_a_tangent_point() -> None:
    """A valid straight plan read on a roadway that bends just after its transition ends: the
    terminal conditions still hold, but its straight follow-on leaves the curving line."""
    p = plan(request(0.8, 0.0, 95.0))
    s_end = float(p.poses[p.metrics.transition_steps, 1])  # along +y from y = 0
    elements = (LineElement(s_end + 0.1), ArcElement(ARC_M, 30.0, "right"), LineElement(40.0))
    bend = Roadway.from_centre_line(CentreLine(2.0, 0.0, math.pi / 2, elements))
    on_bend = replace(p, request=replace(p.request, roadway=bend))
    lat_bound, _ = follow_on_bounds(on_bend.request)
    with pytest.raises(AssertionError) as failed:
        check_plan(on_bend)
    assert repr(lat_bound) in str(failed.value)  # the follow-on's lateral check, no other
    follow = p.poses[p.metrics.transition_steps + 1 :]
    assert np.abs(road_coords(bend, follow[:, 0], follow[:, 1])[1]).max() > 5 * lat_bound


# --- which solves a plan on a bend takes -------------------------------------------------------


def _heuristic_proves_nothing(req: PlanRequest) -> bool:
    """Whether the arc heuristic's controls fail to prove ``req`` feasible (too many steps, or a
    broken limit or requirement): then the search cannot start from a proof."""
    search = CandidateSearch(req)
    v, w = search.guess_v, search.sign * search.guess_w
    return v.size > req.limits.max_steps or bool(violations(req, v, w))


@pytest.mark.parametrize("start", STARTS[:6], ids=lambda s: f"s{s[0]:g}_d{s[1]:g}")
def test_a_plan_the_heuristic_does_not_prove_is_one_capped_main_solve(start: tuple) -> None:
    """Round a bend the arc heuristic needs 21-25 steps from these starts (N = 15), yet the main
    NLP from its controls converges within the probe's cap to a verified plan, which proves
    feasibility itself: no elastic check, no second solve (issue 11's latency)."""
    req = request_in_road_frame(*start, roadway=RIGHT)
    assert _heuristic_proves_nothing(req)
    p = plan(req)
    check_plan(p)
    [only] = p.solver.candidates
    assert (only.steps, only.guess, only.feasible) == (15, "arc", True)
    assert only.iterations <= nlp.PROBE_ITERATIONS


def test_an_infeasible_request_on_a_bend_pays_one_capped_probe(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """1.6 m off and 8 deg away from the line on the arc no 15-step plan exists (the elastic
    check finds a relaxation; the diagnosis is tests/planner/planning/test_diagnosis.py's). The
    probe stops at its cap, not at IPOPT's 300 iterations, and the elastic check runs next
    (the test stops there)."""
    solve = nlp.CorrectionNLP.solve
    solves: list[tuple[str, bool, str, int]] = []

    class ElasticReached(Exception):
        pass

    def recorded(self: nlp.CorrectionNLP, *args: object, **kwargs: bool) -> nlp.NLPResult:
        if self.variant.startswith("elastic"):
            raise ElasticReached
        res = solve(self, *args, **kwargs)  # type: ignore[arg-type]
        solves.append((self.variant, kwargs.get("probe", False), res.status, res.iterations))
        return res

    monkeypatch.setattr(nlp.CorrectionNLP, "solve", recorded)
    req = request_in_road_frame(TANGENT_POINT_M + 2.0, 1.6, 8.0, roadway=RIGHT)
    with pytest.raises(ElasticReached):
        plan(req)
    assert solves == [("main-bend", True, "Maximum_Iterations_Exceeded", nlp.PROBE_ITERATIONS)]


# --- symmetry and the straight case ------------------------------------------------------------


def mirrored(req: PlanRequest, road: Roadway) -> PlanRequest:
    """``req`` mirrored about the first tangent (the line x = 2): on ``road``, the mirror image
    of its roadway."""
    s = req.start
    return replace(req, roadway=road, start=Pose(4.0 - s.x_m, s.y_m, math.pi - s.heading_rad))


def test_a_left_bend_plans_the_mirror_image_of_the_right_bend() -> None:
    for start in STARTS[:6]:
        left = plan(request_in_road_frame(*start, roadway=LEFT))
        right = plan(mirrored(left.request, RIGHT))
        np.testing.assert_allclose(right.v, left.v, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(right.omega, -left.omega, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(right.poses[:, 0], 4.0 - left.poses[:, 0], atol=1e-9)
        np.testing.assert_allclose(right.poses[:, 1], left.poses[:, 1], atol=1e-9)
        lm, rm = left.metrics, right.metrics
        assert rm.derived_area_m2 == pytest.approx(lm.derived_area_m2, abs=1e-6)
        assert rm.swept_area_m2 == pytest.approx(lm.swept_area_m2, abs=1e-6)
        assert rm.overcut_left_m2 == pytest.approx(lm.overcut_right_m2, abs=1e-6)
        assert rm.overcut_right_m2 == pytest.approx(lm.overcut_left_m2, abs=1e-6)


ONE_LINE = Roadway.from_centre_line(CentreLine(2.0, 0.0, math.pi / 2, (LineElement(100.0),)))


@pytest.mark.parametrize("start", OFF_LINE_STARTS + ON_LINE_STARTS)
def test_a_straight_centre_line_plans_as_the_straight_roadway(start: tuple) -> None:
    """One LineElement takes the ``-bend`` solvers; the plan is today's straight one.

    The two NLPs are the same problem written differently (the offset from a piece of zero
    curvature against ``y``), so IPOPT stops at the same optimum within its tolerance of 1e-8:
    the controls agree to 1e-9 from most starts and to 3.2e-8 m (v) and 3.5e-9 rad (omega) from
    the worked example and its mirror image.
    """
    straight: Plan = plan(request(*start))
    one: Plan = plan(request(*start, roadway=ONE_LINE))
    check_plan(one)
    assert one.metrics.transition_steps == straight.metrics.transition_steps
    assert [c.guess for c in one.solver.candidates] == [c.guess for c in straight.solver.candidates]
    np.testing.assert_allclose(one.v, straight.v, rtol=0.0, atol=1e-7)
    np.testing.assert_allclose(one.omega, straight.omega, rtol=0.0, atol=1e-8)
    assert one.metrics.derived_area_m2 == pytest.approx(straight.metrics.derived_area_m2, abs=1e-6)
