"""Measurement gates and the holding state: the chi-square quantile against scipy, the
innovation's Mahalanobis distance against a hand computation, and the tracker's answers to an
outlier, a heading jump, a pose off the line, a failed replan, and a relocalisation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from planner.control import tracking
from planner.control.config import FilterConfig, TrackerConfig
from planner.control.state import TrackerOutput, TrackerState
from planner.control.tracking import relocalise, start, step
from planner.estimation.gating import GateConfig, chi2_quantile, chi2_sf, corridor_excess_m
from planner.estimation.model import ROADHEADER_UKF, hx, initial_belief, measurement_noise
from planner.estimation.ukf import Innovation, UKFState, innovation, mahalanobis, predict, repaired
from planner.model.errors import InvalidParameter, PlanInfeasible
from planner.model.plan import Plan
from planner.model.problem import Limits
from planner.model.roadway import Roadway
from planner.sim.plant import NoiseModel, Plant
from planner.sim.scenarios import BEND_ROADWAY, scenario
from planner.sim.simulation import run_seeds
from tests.common import VEHICLE, json_round_trip, offset, request

REQUEST = request(0.8, 0.0, 95.0, limits=Limits(max_steps=20))
UKF = TrackerConfig(request=REQUEST, filter=FilterConfig(kind="svd-ukf"), horizon_steps=30)
RAW = replace(UKF, filter=FilterConfig(kind="none"))
STEP_S = REQUEST.limits.step_duration_s


@pytest.fixture(scope="module")
def plan() -> Plan:
    return start(UKF)[1]


def drive(config: TrackerConfig, plan: Plan, steps: int, seed: int = 5):
    """``steps`` good measurements of a simulated machine: (state, plant, last output)."""
    state, _ = start(config, plan)
    plant = Plant(plan.request.start.as_tuple(), VEHICLE, NoiseModel(), seed)
    out = None
    for _ in range(steps):
        state, out = step(config, state, plant.measure())
        assert out.measurement.accepted, out.measurement
        plant.step(out.command.wheel_left_rad_per_step, out.command.wheel_right_rad_per_step)
    return state, plant, out


def wheels(out: TrackerOutput) -> tuple[float, float]:
    return out.command.wheel_left_rad_per_step, out.command.wheel_right_rad_per_step


# --- the chi-square quantile and the Mahalanobis distance -----------------------------------------


@pytest.mark.parametrize("dof", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("probability", [0.5, 0.9, 0.99, 0.9999, 1.0 - 1e-9])
def test_chi2_quantile_matches_scipy(dof: int, probability: float) -> None:
    ours = chi2_quantile(probability, dof)
    assert ours == pytest.approx(stats.chi2.ppf(probability, dof), rel=1e-11)
    assert chi2_sf(ours, dof) == pytest.approx(stats.chi2.sf(ours, dof), rel=1e-9)


def test_default_gate_threshold_is_the_3_dof_quantile() -> None:
    assert GateConfig().innovation_threshold == pytest.approx(stats.chi2.ppf(0.9999, 3), rel=1e-11)


def test_mahalanobis_against_a_hand_computation() -> None:
    # S^-1 of the block [[4, 2], [2, 3]] is [[3, -2], [-2, 4]] / 8; y = (2, 1, 0.5):
    # (3*4 - 2*2*2*1 + 4*1) / 8 + 0.5^2 / 1 = 1 + 0.25
    S = np.array([[4.0, 2.0, 0.0], [2.0, 3.0, 0.0], [0.0, 0.0, 1.0]])
    y = np.array([2.0, 1.0, 0.5])
    assert mahalanobis(Innovation(y, S, np.zeros((5, 3)))) == pytest.approx(math.sqrt(1.25))


def test_innovation_of_the_linear_pose_measurement_is_exact_and_wrapped() -> None:
    # h picks the pose: the unscented transform is exact, S = P_pose + R and Pxz = P[:, :3]
    P = np.diag([0.04, 0.09, 0.01, 0.002, 0.003])
    P[0, 1] = P[1, 0] = 0.01
    P[2, 3] = P[3, 2] = 0.001
    prior = UKFState(np.array([1.0, 2.0, math.pi - 0.01, 0.2, 0.25]), P, 0)
    R = measurement_noise()
    z = np.array([1.3, 1.8, -math.pi + 0.02])  # 0.03 rad away, across the wrap
    inn = innovation(prior, z, hx, R, ROADHEADER_UKF)
    np.testing.assert_allclose(inn.y, [0.3, -0.2, 0.03], atol=1e-12)
    np.testing.assert_allclose(inn.S, P[:3, :3] + R, atol=1e-12)
    np.testing.assert_allclose(inn.Pxz, P[:, :3], atol=1e-12)
    hand = float(inn.y @ np.linalg.inv(P[:3, :3] + R) @ inn.y)
    assert mahalanobis(inn) == pytest.approx(math.sqrt(hand), rel=1e-12)


def test_corridor_excess() -> None:
    road = Roadway()  # x = 2 m, 5 m wide
    assert corridor_excess_m([0.8, 3.0, 0.0], road) == pytest.approx(-1.3)
    assert corridor_excess_m([2.0 + 29.0, 0.0, 0.0], road) == pytest.approx(26.5)
    assert corridor_excess_m([2.0 - 4.5, 100.0, 0.0], road) == pytest.approx(2.0)


def test_corridor_excess_round_a_bend() -> None:
    """Against the curved line: the bend's centre is at (32, 8), 30 m right of its tangent
    point (2, 8); a point at radius rho from it is |rho - 30| off the centre line."""
    road = BEND_ROADWAY
    for phi in (0.2, 0.8, 1.4):  # round from the tangent point, within the 90 deg arc
        for rho, excess in ((30.0, -2.5), (33.5, 1.0), (25.0, 2.5), (31.0, -1.5)):
            z = [32.0 - rho * math.cos(phi), 8.0 + rho * math.sin(phi), 0.0]
            assert corridor_excess_m(z, road) == pytest.approx(excess, abs=1e-9)
    # on the first tangent produced (x = 2 m) 22 m past the bend's start: on a straight
    # roadway that is the centre line, round the bend 7.2 m outside it
    rho = math.hypot(30.0, 22.0)
    assert corridor_excess_m([2.0, 30.0, 0.0], road) == pytest.approx(rho - 30.0 - 2.5, abs=1e-9)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("gate.innovation_probability", {"innovation_probability": 1.0}),
        ("gate.innovation_probability", {"innovation_probability": 0.3}),
        ("gate.noise_sigmas", {"noise_sigmas": 0.5}),
        ("gate.corridor_margin_m", {"corridor_margin_m": -1.0}),
        ("gate.start_radius_m", {"start_radius_m": math.nan}),
        ("gate.start_heading_tolerance_deg", {"start_heading_tolerance_rad": 4.0}),
        ("gate.max_consecutive_rejections", {"max_consecutive_rejections": 0}),
        ("gate.max_consecutive_rejections", {"max_consecutive_rejections": 2.0}),
    ],
)
def test_gate_config_is_checked_naming_the_wire_field(field: str, kwargs: dict) -> None:
    with pytest.raises(InvalidParameter) as info:
        GateConfig(**kwargs)
    assert info.value.field == field


# --- covariance repair ----------------------------------------------------------------------------


def test_repair_floor_is_tied_to_the_process_noise() -> None:
    belief = initial_belief([0.8, 0.0, math.radians(95.0)])
    P = belief.P.copy()
    P[3, 4] = P[4, 3] = 1.5 * math.sqrt(P[3, 3] * P[4, 4])  # indefinite
    Q = np.diag([1e-3, 1e-3, 1e-4, 4e-6, 4e-6])
    ours = predict(UKFState(belief.x, P, 0), lambda s: s, Q, ROADHEADER_UKF)
    assert ours.repairs == 1
    # the clipped direction is (1, -1)/sqrt 2 on the slips: floor 0.1 * 4e-6, then + Q there
    v = np.array([0, 0, 0, 1.0, -1.0]) / math.sqrt(2.0)
    assert float(v @ ours.P @ v) == pytest.approx(0.1 * 4e-6 + 4e-6, rel=1e-6)
    assert float(v @ ours.P @ v) > 1e3 * ROADHEADER_UKF.eig_floor


def test_symmetrisations_beyond_round_off_are_counted() -> None:
    belief = initial_belief([0.8, 0.0, 1.6])
    P = belief.P.copy()
    P[0, 1] = 1e-4  # P[1, 0] stays 0
    fixed = repaired(UKFState(belief.x, P, 0), ROADHEADER_UKF)
    assert fixed.symmetrisations == 1
    assert fixed.repairs == 0
    np.testing.assert_array_equal(fixed.P, fixed.P.T)
    again = repaired(fixed, ROADHEADER_UKF)  # round-off asymmetry is not counted
    assert again.symmetrisations == 1


def test_a_repair_is_reported_in_the_step_faults(plan) -> None:
    state, plant, _ = drive(UKF, plan, 2)
    P = np.array(state.belief_cov)
    P[3, 4] = P[4, 3] = 1.5 * math.sqrt(P[3, 3] * P[4, 4])
    morbid = replace(state, belief_cov=tuple(tuple(r) for r in P))
    after, out = step(UKF, morbid, plant.measure())
    assert after.repairs == state.repairs + 1
    kinds = [f.kind for f in out.faults]
    assert "covariance-repaired" in kinds


# --- outliers -------------------------------------------------------------------------------------


def test_an_outlier_between_good_poses_is_rejected_and_the_estimate_stays(plan) -> None:
    state, plant, _ = drive(UKF, plan, 4)
    truth = plant.pose.copy()
    outlier = truth + np.array([0.0, 50.0, 0.0])  # 50 m along the corridor: inside it
    state, out = step(UKF, state, outlier)
    assert not out.measurement.accepted
    assert out.measurement.reason == "step-length"
    assert out.measurement.mahalanobis is not None and out.measurement.mahalanobis > 100
    assert [f.kind for f in out.faults] == ["measurement-rejected"]
    assert out.status == "executing"
    assert np.hypot(*(out.estimate[:2] - truth[:2])) < 0.2
    assert state.belief_x is not None
    np.testing.assert_array_equal(state.belief_x[:3], out.estimate)  # the prediction, unfused
    assert state.consecutive_rejections == 1
    # the command follows the prediction: forward, no counter-rotation
    assert min(wheels(out)) >= 0.0 and out.command.v_m_per_step > 0.0
    plant.step(*wheels(out))
    state, nxt = step(UKF, state, plant.measure())
    assert nxt.measurement.accepted
    assert nxt.measurement.reason is None
    assert nxt.faults == ()
    assert state.consecutive_rejections == 0
    assert np.hypot(*(nxt.estimate[:2] - plant.pose[:2])) < 0.2


def test_a_small_outlier_is_caught_by_the_innovation_gate(plan) -> None:
    state, plant, _ = drive(UKF, plan, 4)
    truth = plant.pose.copy()
    state, out = step(UKF, state, offset(truth, lateral=0.5))  # within a step, 10+ sigma
    assert not out.measurement.accepted
    assert out.measurement.reason == "innovation"
    assert math.sqrt(GateConfig().innovation_threshold) < out.measurement.mahalanobis
    assert np.hypot(*(out.estimate[:2] - truth[:2])) < 0.2
    # with the innovation gate off the same pose is fused and pulls the estimate
    loose = replace(UKF, gate=GateConfig(innovation_gate=False))
    state2, _, _ = drive(loose, plan, 4)
    _, fused = step(loose, state2, offset(truth, lateral=0.5))
    assert fused.measurement.accepted


def test_three_outliers_hold_the_session_with_zero_wheel_speeds(plan) -> None:
    state, plant, _ = drive(UKF, plan, 3)
    outs = []
    for k in range(3):
        state, out = step(UKF, state, plant.pose + np.array([0.0, 40.0 + k, 0.0]))
        outs.append(out)
        plant.step(*wheels(out))
    assert [o.status for o in outs] == ["executing", "executing", "holding"]
    assert all(not o.measurement.accepted for o in outs)
    assert min(wheels(outs[0])) >= 0.0 and outs[0].command.v_m_per_step > 0.0
    held = outs[-1]
    assert wheels(held) == (0.0, 0.0)
    assert (held.command.v_m_per_step, held.command.omega_rad_per_step) == (0.0, 0.0)
    assert {f.kind for f in held.faults} == {"measurement-rejected", "holding"}
    assert state.status == "holding"
    assert json_round_trip(state) == state
    # holding: good poses are answered, not fused, with zero wheel speeds
    belief = state.belief_x
    state, again = step(UKF, state, plant.measure())
    assert again.status == "holding"
    assert again.measurement.reason == "holding"
    assert wheels(again) == (0.0, 0.0)
    assert state.belief_x == belief
    assert again.sequence == 7
    # relocalise: the filter at the pose, a new plan from it, executing again
    fix = plant.pose.copy()
    state, back = relocalise(UKF, state, fix)
    assert back.status == "executing"
    assert state.status == "executing"
    assert back.sequence == 8
    assert back.replanned and back.plan is not None
    np.testing.assert_allclose(back.plan.request.start.as_tuple(), fix, atol=1e-12)
    np.testing.assert_allclose(back.estimate, fix, atol=1e-12)
    assert state.belief_x is not None
    np.testing.assert_allclose(state.belief_x[:3], fix, atol=1e-12)
    assert state.consecutive_rejections == 0
    assert back.command.v_m_per_step > 0.0 and min(wheels(back)) >= 0.0
    plant.step(*wheels(back))
    state, after = step(UKF, state, plant.measure())
    assert after.measurement.accepted and after.status == "executing"


def test_a_93_degree_heading_jump_is_rejected_and_never_counter_rotates(plan) -> None:
    for config in (UKF, RAW):
        state, plant, _ = drive(config, plan, 3)
        jumped = plant.pose + np.array([0.0, 0.0, math.radians(93.0)])
        state, out = step(config, state, jumped)
        assert not out.measurement.accepted
        assert out.measurement.reason == "turn"
        left, right = wheels(out)
        assert left >= 0.0 and right >= 0.0
        assert abs(out.estimate[2] - plant.pose[2]) < math.radians(5.0)


def test_a_pose_29_m_off_the_line_holds_at_once(plan) -> None:
    for config in (UKF, RAW):
        state, plant, _ = drive(config, plan, 2)
        off = np.array([2.0 + 29.0, plant.pose[1], plant.pose[2]])
        state, out = step(config, state, off)
        assert out.status == "holding"
        assert out.measurement.reason == "outside-corridor"
        assert wheels(out) == (0.0, 0.0)
        assert state.consecutive_rejections == 1


def test_a_first_pose_outside_the_corridor_holds_and_a_far_one_is_rejected(plan) -> None:
    state, _ = start(UKF, plan)
    _, out = step(UKF, state, [1000.0, 0.0, math.radians(95.0)])
    assert out.status == "holding"
    assert out.measurement.reason == "outside-corridor"
    assert wheels(out) == (0.0, 0.0)
    far = offset(np.array(plan.poses[0]), along=20.0)  # in the corridor, 20 m from the start
    state, out = step(UKF, state, far)
    assert (out.status, out.measurement.reason) == ("executing", "far-from-start")
    assert wheels(out) == (0.0, 0.0)
    assert state.belief_x is None  # nothing to fuse into yet
    state, out = step(UKF, state, plan.poses[0])
    assert out.measurement.accepted
    assert out.command.v_m_per_step > 0.0


def test_without_a_filter_the_physical_gate_still_applies(plan) -> None:
    state, plant, _ = drive(RAW, plan, 3)
    truth = plant.pose.copy()
    state, out = step(RAW, state, truth + np.array([0.0, 5.0, 0.0]))
    assert (out.measurement.accepted, out.measurement.reason) == (False, "step-length")
    assert out.measurement.mahalanobis is None
    # the estimate is the dead-reckoned prediction, not the measurement
    assert np.hypot(*(out.estimate[:2] - truth[:2])) < 0.2
    assert json_round_trip(state) == state


# --- replan failures ------------------------------------------------------------------------------


def _failing_plan_for(*args, **kwargs):
    raise PlanInfeasible("no plan from here (test)", ())


def test_a_failed_replan_is_a_fault_and_the_current_plan_is_kept(plan, monkeypatch) -> None:
    monkeypatch.setattr(tracking, "plan_for", _failing_plan_for)
    state, _ = start(RAW, plan)
    state, out = step(RAW, state, offset(np.array(plan.poses[0]), lateral=-0.8))  # past 0.5 m
    assert not out.replanned
    assert out.status == "executing"
    assert [f.kind for f in out.faults] == ["replan-failed"]
    assert "no plan from here" in out.faults[0].detail
    assert out.command.v_m_per_step > 0.0  # still tracking the current plan
    assert state.index == 1


def test_a_failed_replan_at_the_end_of_the_plan_holds(plan, monkeypatch) -> None:
    state, plant, _ = drive(RAW, plan, 2)
    used_up = replace(state, index=len(state.plan_v))
    monkeypatch.setattr(tracking, "plan_for", _failing_plan_for)
    state, out = step(RAW, used_up, plant.measure())
    assert out.status == "holding"
    assert wheels(out) == (0.0, 0.0)
    assert {f.kind for f in out.faults} == {"replan-failed", "holding"}


def test_a_failed_replan_of_a_relocalisation_keeps_holding(plan, monkeypatch) -> None:
    state, _ = start(UKF, plan)
    state, _ = step(UKF, state, [31.0, 0.0, 1.6])
    assert state.status == "holding"
    monkeypatch.setattr(tracking, "plan_for", _failing_plan_for)
    state, out = relocalise(UKF, state, plan.poses[0])
    assert out.status == "holding"
    assert "replan-failed" in {f.kind for f in out.faults}


def test_a_relocalisation_outside_the_corridor_is_refused(plan) -> None:
    state, _ = start(UKF, plan)
    state, _ = step(UKF, state, [31.0, 0.0, 1.6])
    with pytest.raises(InvalidParameter) as info:
        relocalise(UKF, state, [31.0, 0.0, 1.6])
    assert info.value.field == "pose"
    assert "corridor" in info.value.message


def test_closed_sessions_refuse_relocalisation(plan) -> None:
    state, _ = start(UKF, plan)
    for status in ("succeeded", "aborted"):
        with pytest.raises(InvalidParameter):
            relocalise(UKF, replace(state, status=status), plan.poses[0])


def test_old_stored_states_without_the_new_fields_still_load(plan) -> None:
    state, _ = start(UKF, plan)
    names = ["plan_start", "plan_v", "plan_omega", "plan_poses", "transition_steps", "index"]
    names += ["belief_x", "belief_cov", "repairs", "last_wheels", "replans", "status", "sequence"]
    old = {name: getattr(state, name) for name in names}
    restored = TrackerState(**old)
    assert restored == state


def test_an_infeasible_replan_from_a_real_pose_is_a_fault(plan) -> None:
    # 35 deg off the start heading and 0.5 m further out: inside the start gate, but no plan
    # from there meets the terminal tolerance within 20 steps (no monkeypatching)
    state, _ = start(RAW, plan)
    state, out = step(RAW, state, [0.3, 0.0, math.radians(130.0)])
    assert out.measurement.accepted
    assert (out.status, out.replanned) == ("executing", False)
    (fault,) = out.faults
    assert fault.kind == "replan-failed"
    assert fault.detail.startswith("PlanInfeasible: ")
    assert state.replans == 0
    assert state.plan_start == plan.request.start.as_tuple()  # the current plan is kept


@pytest.mark.parametrize(
    "name", ["traj1-noisy-svdukf", "traj1-noisy-raw", "slip-bias", "bend-noisy-svdukf"]
)
def test_the_noisy_scenarios_reject_no_good_measurement(name: str) -> None:
    """Good poses pass the gates (docs/tracking.md: 0 of 3000 over 100 seeds); the filter's
    distances look like a chi-square with 3 dof (median 1.54), well under the 4.59 threshold."""
    results = run_seeds(scenario(name), range(8))
    checks = [s.output.measurement for r in results for s in r.steps]
    assert len(checks) == 8 * 30
    assert all(c.accepted for c in checks)
    assert all(r.steps[-1].output.status == "executing" for r in results)
    distances = [c.mahalanobis for c in checks if c.mahalanobis is not None]
    if name == "traj1-noisy-raw":
        assert distances == []
    else:
        assert 1.2 < float(np.median(distances)) < 1.9
        assert max(distances) < math.sqrt(GateConfig().innovation_threshold)


def test_online_replans_plan_fast_whatever_the_request_asks(plan: Plan) -> None:
    """The machine waits for a replan: no exact-area refinement (seconds) on the way."""
    best = replace(UKF, request=replace(UKF.request, quality="best"))
    state, _ = start(best, plan)
    state, out = relocalise(best, state, plan.poses[1])
    assert out.plan is not None and out.status == "executing"
    assert out.plan.request.quality == "fast"
    assert out.plan.solver.refine_scores == 0  # no exact score spent on a refinement
