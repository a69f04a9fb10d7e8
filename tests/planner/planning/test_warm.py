"""The warm correction (planner/planning/warm.py): the previous plan's controls moved onto a new
start without an NLP solve.

Checked against independent references: the end pose by the oracle's own arc rollout
(tests/oracle.py), the limits row by row against the controls they came from, "cuts nothing"
against the exact shapely score, and the replan against the cold plan of the same request
(which must not be better by more than 1e-6 m^2).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.model.plan import Plan
from planner.planning import nlp
from planner.planning.assemble import corners_cut, plan_controls
from planner.planning.candidates import fit
from planner.planning.geometry import score
from planner.planning.search import CORRECTED_STATUS, WARM_GUESS, WarmStart, plan
from planner.planning.warm import TARGET_SHARE, corrected
from tests.common import request_in_road_frame
from tests.oracle import check_plan, resimulate
from tests.planner.planning.test_warm_replans import off_path

START = (-2.0, 0.6, 5.0)
"""(s [m], d [m], heading [deg]) in the road frame, 0.6 m left and 5 deg away: the plan from it
cuts nothing."""
AT_LIMITS = (0.0, 0.9, 8.0)
"""0.9 m left, 8 deg away: the plan from it turns at the limit, changes its turn at the limit
and takes minimum steps."""
AREA_EQUAL_M2 = 1e-6


@functools.cache
def previous() -> Plan:
    p = plan(request_in_road_frame(*START))
    assert p.metrics.derived_area_m2 == 0.0
    return p


def guess(p: Plan, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The warm guess of a 15-step replan after k steps of ``p`` (mine frame)."""
    w = WarmStart.from_plan(p, k)
    return fit(np.array(w.v), 15, p.request.limits.max_step_m), fit(np.array(w.omega), 15, 0.0)


def count_solves(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The variants of every NLP solve from now on, in order (the list fills as they run)."""
    solves: list[str] = []
    solve = nlp.CorrectionNLP.solve

    def counted(self: nlp.CorrectionNLP, *args: object, **kwargs: bool) -> nlp.NLPResult:
        solves.append(self.variant)
        return solve(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(nlp.CorrectionNLP, "solve", counted)
    return solves


@pytest.mark.parametrize("k", [1, 4, 8])
@pytest.mark.parametrize("offset", [(0.01, 0.1), (-0.01, -0.1)])
def test_the_corrected_controls_end_on_the_line(k: int, offset: tuple[float, float]) -> None:
    """The uncorrected guess ends several cm off the line (outside the 1 cm tolerance); the
    correction ends within half the tolerances, re-simulated by the oracle's arc step."""
    p = previous()
    req = off_path(p, k, *offset)
    gv, gw = guess(p, k)
    start = req.start.as_tuple()
    raw_end = resimulate(start, gv, gw)[-1]
    assert abs(2.0 - raw_end[0]) > req.requirements.terminal_lateral_tol_m  # the line is x = 2
    fixed = corrected(req, gv, gw)
    assert fixed is not None
    v, w = fixed
    end = resimulate(start, v, w)[-1]
    tol = req.requirements
    assert abs(end[0] - 2.0) <= TARGET_SHARE * tol.terminal_lateral_tol_m + 1e-9
    assert abs(end[2] - math.pi / 2) <= TARGET_SHARE * tol.terminal_heading_tol_rad + 1e-12
    # a small change: the start moved by 1 cm and 0.1 deg
    assert np.abs(w - gw).max() < math.radians(0.2)
    assert np.abs(v - gv).max() < 0.05


def test_the_limits_the_previous_plan_touches_are_held() -> None:
    """Turns at the turn limit, minimum steps and turn changes at the turn-change limit in the
    guess keep their values (to rounding) in the corrected controls."""
    p = plan(request_in_road_frame(*AT_LIMITS))
    req = off_path(p, 1, 0.01, 0.1)
    lim = req.limits
    gv, gw = guess(p, 1)
    fixed = corrected(req, gv, gw)
    assert fixed is not None
    v, w = fixed
    at_turn = np.abs(np.abs(gw) - lim.max_turn_rad_per_step) < 1e-7
    at_step = np.abs(gv - lim.min_step_m) < 1e-7
    change = np.diff(gw)
    at_change = np.abs(np.abs(change) - lim.max_turn_change_rad_per_step) < 1e-7
    assert at_turn.any() and at_step.any() and at_change.any()  # the case tests something
    np.testing.assert_allclose(w[at_turn], gw[at_turn], rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(v[at_step], gv[at_step], rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(np.diff(w)[at_change], change[at_change], rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("k", [2, 6])
def test_a_replan_that_cuts_nothing_takes_no_solve(monkeypatch: pytest.MonkeyPatch, k: int) -> None:
    """1 cm / 0.1 deg off the path: the corrected controls are the plan, no IPOPT solve runs,
    the oracle accepts it and the cold plan of the same request is no better."""
    p = previous()
    req = off_path(p, k, 0.01, 0.1)
    cold = plan(req)
    solves = count_solves(monkeypatch)
    warm = plan(req, warm=WarmStart.from_plan(p, k))
    assert solves == []
    [only] = warm.solver.candidates
    assert (only.guess, only.status, only.feasible) == (WARM_GUESS, CORRECTED_STATUS, True)
    assert warm.metrics.transition_steps == cold.metrics.transition_steps
    check_plan(warm)
    _, areas = score(req.start.as_tuple(), warm.v, warm.omega, req.vehicle, req.roadway)
    assert areas.derived_area_m2 <= AREA_EQUAL_M2
    assert warm.metrics.derived_area_m2 <= cold.metrics.derived_area_m2 + AREA_EQUAL_M2


def test_no_correction_on_a_bend() -> None:
    from tests.planner.planning.test_bend_planning import RIGHT

    req = request_in_road_frame(10.0, 0.3, 1.0, roadway=RIGHT)
    assert corrected(req, np.full(15, 0.8), np.zeros(15)) is None
    assert corners_cut(req, np.full(15, 0.8), np.zeros(15)) is None


@settings(max_examples=40, deadline=None)
@given(
    d=st.floats(-1.6, 1.6),
    heading_deg=st.floats(-6.0, 6.0),
    turns_deg=st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=15),
)
def test_the_corners_tell_a_cut_as_the_exact_score_does(
    d: float, heading_deg: float, turns_deg: list[float]
) -> None:
    """Whenever the corner test says the plan cuts nothing, the exact shapely score finds no
    derived area; whenever it says the plan cuts, the score finds some."""
    req = request_in_road_frame(0.0, d, heading_deg)
    w = np.radians(np.array(turns_deg))
    v = np.full(w.size, 0.8)
    cut = corners_cut(req, v, w)
    all_v, all_w = plan_controls(req, v, w)
    _, areas = score(req.start.as_tuple(), all_v, all_w, req.vehicle, req.roadway)
    if cut is False:
        assert areas.derived_area_m2 <= 1e-12
    if cut is True:
        assert areas.derived_area_m2 > 0.0
