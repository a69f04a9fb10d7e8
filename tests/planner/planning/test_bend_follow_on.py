"""Follow-on steps that cross a tangent point follow the line.

Each follow-on step turns by the tangent's change over the chainage it drives, so a step that
starts on a straight and ends on an arc turns by part of ``kappa v``. Turning by the curvature
at the step's start instead (an earlier version) changed the turn by the whole ``kappa v`` at
once, 1.53 deg for 0.8 m steps on a 30 m radius, over the 1.5 deg/step turn-change limit, so the
plan failed with SolverFailed; with shorter steps it left a heading error that drove the
follow-on 0.3-0.6 m off the arc. The oracle (tests/oracle.py) checks the follow-on stays on the
curved line.
"""

from __future__ import annotations

import math

from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.problem import Limits
from planner.model.roadway import Roadway
from planner.planning.search import plan
from tests.common import request_in_road_frame
from tests.oracle import check_plan


def bend_after(tangent_m: float) -> Roadway:
    elements = (LineElement(tangent_m), ArcElement(30.0, 30.0, "right"), LineElement(40.0))
    return Roadway.from_centre_line(CentreLine(2.0, 0.0, math.pi / 2, elements))


def test_a_follow_on_into_a_bend_is_planned() -> None:
    # the worked example, 20 m before a 30 m-radius bend, with a follow-on that reaches it
    req = request_in_road_frame(0.0, 1.2, 5.0, roadway=bend_after(20.0), follow_on_steps=60)
    check_plan(plan(req))


def test_a_follow_on_into_a_bend_stays_on_the_line() -> None:
    # 0.72 m steps (the tracker's margin): 1.375 deg per step on the arc, within the turn-change
    # limit, but the step that meets the tangent point at 20.3 m part-way turns by 0
    req = request_in_road_frame(
        0.0, 1.2, 5.0, roadway=bend_after(20.3), follow_on_steps=60, limits=Limits(max_step_m=0.72)
    )
    check_plan(plan(req))
