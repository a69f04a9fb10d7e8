"""The tracker: storable state, filter start, replanning, session status and input checks."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.control.config import FilterConfig, ReplanPolicy, TrackerConfig
from planner.control.law import CommandLimits, ControllerGains, clamp, pose_in_frame, sliding_mode
from planner.control.state import TrackerOutput
from planner.control.tracking import start, step
from planner.estimation.gating import GateConfig
from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import Limits
from planner.model.vehicle import Slip, max_wheel_speed_rad_per_step
from planner.sim.plant import NoiseModel, Plant
from tests.common import VEHICLE, json_round_trip, offset, request

REQUEST = request(0.8, 0.0, 95.0, limits=Limits(max_steps=20))
POLICY = ReplanPolicy(
    lateral_threshold_m=0.5, heading_threshold_rad=math.radians(6.0), along_threshold_m=1.5
)
"""Thresholds pinned here, so that the cases below do not depend on the defaults."""
UKF = TrackerConfig(
    request=REQUEST, filter=FilterConfig(kind="svd-ukf"), replan=POLICY, horizon_steps=3
)
RAW = replace(UKF, filter=FilterConfig(kind="none"))


@pytest.fixture(scope="module")
def plan() -> Plan:
    """The worked example's plan (planning does not depend on the filter)."""
    return start(UKF)[1]


# --- the state is plain data ---------------------------------------------------------------------


def assert_same_output(a: TrackerOutput, b: TrackerOutput) -> None:
    assert a.sequence == b.sequence
    np.testing.assert_array_equal(a.estimate, b.estimate)
    np.testing.assert_array_equal(a.error, b.error)
    assert a.slip == b.slip
    assert a.command == b.command
    assert (a.reference_index, a.replanned, a.status) == (b.reference_index, b.replanned, b.status)
    assert (a.plan is None) == (b.plan is None)
    if a.plan is not None and b.plan is not None:
        np.testing.assert_array_equal(a.plan.v, b.plan.v)
        np.testing.assert_array_equal(a.plan.omega, b.plan.omega)


def test_state_survives_json_and_continues_bit_identically(plan):
    # a tight lateral threshold makes the noisy run replan, so the continuation covers replans
    config = replace(UKF, replan=replace(POLICY, lateral_threshold_m=0.04, max_replans=2))
    config = replace(config, horizon_steps=12)
    state, _ = start(config, plan)
    plant = Plant(plan.request.start.as_tuple(), VEHICLE, NoiseModel(), seed=4)
    for _ in range(4):
        state, out = step(config, state, plant.measure())
        plant.step(out.command.wheel_left_rad_per_step, out.command.wheel_right_rad_per_step)
    assert state.belief_x is not None
    assert state.belief_cov is not None

    restored = json_round_trip(state)
    assert restored == state
    assert isinstance(restored.belief_cov, tuple)
    assert isinstance(restored.belief_cov[0], tuple)
    assert isinstance(restored.plan_start, tuple)

    replans = 0
    for _ in range(8):
        z = plant.measure()
        state, out = step(config, state, z)
        restored, out_restored = step(config, json_round_trip(restored), z)
        assert_same_output(out, out_restored)
        assert restored == state
        replans += out.replanned
        plant.step(out.command.wheel_left_rad_per_step, out.command.wheel_right_rad_per_step)
    assert replans >= 1  # the continuation did replan, through the stored state


def test_fresh_state_round_trips_with_nones(plan):
    state, _ = start(RAW, plan)
    assert state.belief_x is None
    assert state.last_wheels is None
    assert json_round_trip(state) == state
    after, _ = step(RAW, state, plan.poses[0])
    assert after.belief_x is None  # no filter: nothing to store
    assert json_round_trip(after) == after


# --- filter start --------------------------------------------------------------------------------


def test_first_measurement_initialises_the_filter(plan):
    state, _ = start(UKF, plan)
    assert state.belief_x is None
    assert state.sequence == 0
    z = np.array(plan.poses[0])
    state, out = step(UKF, state, z)
    np.testing.assert_array_equal(out.estimate, z)
    assert state.belief_x == pytest.approx((*z, 0.225, 0.225), abs=1e-15)
    assert out.slip == Slip(0.225, 0.225)  # the planning slip, until the filter learns
    prior_sigma = getattr(UKF.filter, "slip_prior_sigma", None)
    prior = (0.35 - 0.1) ** 2 / 12.0 if prior_sigma is None else prior_sigma**2
    expected_cov = np.diag([0.03**2, 0.03**2, math.radians(1.5) ** 2, prior, prior])
    np.testing.assert_allclose(np.array(state.belief_cov), expected_cov, rtol=1e-12, atol=0)
    assert state.repairs == 0
    assert state.sequence == 1
    assert state.index == 1
    assert out.reference_index == 0
    assert not out.replanned
    assert state.last_wheels == (
        out.command.wheel_left_rad_per_step,
        out.command.wheel_right_rad_per_step,
    )


def test_second_measurement_is_filtered(plan):
    state, _ = start(UKF, plan)
    state, out = step(UKF, state, plan.poses[0])
    z = offset(plan.poses[1], lateral=0.05)
    state, out = step(UKF, state, z)
    # the estimate is pulled towards the measurement, not set to it
    lateral = pose_in_frame(out.estimate, plan.poses[1])[1]
    assert 0.0 < lateral < 0.05
    cov = np.array(state.belief_cov)
    # the posterior is tighter than the measurement alone (P+ = (P-^-1 + R^-1)^-1 < R)
    assert cov[0, 0] < 0.03**2
    assert cov[1, 1] < 0.03**2


def test_known_slip_is_used_for_the_wheels(plan):
    known = Slip(0.3, 0.15)
    config = replace(UKF, known_slip=known)
    state, _ = start(config, plan)
    state, out = step(config, state, plan.poses[0])
    assert out.slip == known
    assert state.belief_x[3:] == (0.3, 0.15)


# --- replanning ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "move",
    [
        {"lateral": -0.8},  # POLICY: 0.5 m
        {"lateral": 0.7},
        {"heading": math.radians(8.0)},  # 6 deg
        {"along": -2.0},  # 1.5 m
    ],
)
def test_error_past_a_threshold_replans_from_the_estimate(plan, move):
    state, _ = start(RAW, plan)
    z = offset(plan.poses[0], **move)
    state, out = step(RAW, state, z)
    assert out.replanned
    assert out.plan is not None
    np.testing.assert_allclose(out.plan.request.start.as_tuple(), out.estimate, atol=1e-12)
    np.testing.assert_allclose(state.plan_start, z, atol=1e-12)
    np.testing.assert_allclose(state.reference_poses[0], z, atol=1e-12)
    np.testing.assert_array_equal(state.plan_v, out.plan.v)
    assert state.replans == 1
    assert out.reference_index == 0
    assert state.index == 1
    np.testing.assert_allclose(out.error, 0.0, atol=1e-12)
    # on the new plan's start the law asks for the plan's first control
    assert out.command.v_m_per_step == pytest.approx(out.plan.v[0], abs=1e-12)
    assert out.command.omega_rad_per_step == pytest.approx(out.plan.omega[0], abs=1e-12)


def test_filtered_estimate_far_off_replans_from_the_estimate(plan):
    # one accepted pose moves the filtered heading past the 6 deg threshold only with the
    # innovation gate off (with it, the 12 deg jump is rejected: see test_gating.py)
    config = replace(UKF, gate=GateConfig(innovation_gate=False))
    state, _ = start(config, plan)
    state, first = step(config, state, plan.poses[0])
    assert not first.replanned
    state, out = step(config, state, offset(plan.poses[1], heading=math.radians(12.0)))
    assert out.measurement.accepted
    assert abs(pose_in_frame(out.estimate, plan.poses[1])[2]) > POLICY.heading_threshold_rad
    assert out.replanned
    assert out.plan is not None
    np.testing.assert_allclose(out.plan.request.start.as_tuple(), out.estimate, atol=1e-12)
    np.testing.assert_allclose(state.plan_start, out.estimate, atol=1e-12)
    assert state.belief_x is not None
    np.testing.assert_allclose(state.belief_x[:3], out.estimate, atol=1e-12)  # belief kept
    assert state.sequence == 2
    assert state.index == 1


@pytest.mark.parametrize(
    "move", [{"lateral": -0.4}, {"heading": math.radians(4.0)}, {"along": 1.0}]
)
def test_error_within_the_thresholds_keeps_the_plan(plan, move):
    state, _ = start(RAW, plan)
    z = offset(plan.poses[0], **move)
    state, out = step(RAW, state, z)
    assert not out.replanned
    assert out.plan is None
    assert state.plan_start == plan.request.start.as_tuple()
    expected = [move.get("along", 0.0), move.get("lateral", 0.0), move.get("heading", 0.0)]
    np.testing.assert_allclose(out.error, expected, atol=1e-12)
    lim = REQUEST.limits
    limits = CommandLimits(
        lim.max_step_m,
        lim.max_turn_rad_per_step,
        max_wheel_speed_rad_per_step(VEHICLE, lim.step_duration_s),
    )
    v, omega = sliding_mode(
        pose_in_frame(plan.poses[0], z), plan.v[0], plan.omega[0], 0.0, RAW.gains
    )
    assert out.command == clamp(v, omega, limits, VEHICLE, REQUEST.slip)


def test_replanning_can_be_disabled_and_is_bounded(plan):
    off = replace(RAW, replan=replace(POLICY, enabled=False))
    state, _ = start(off, plan)
    _, out = step(off, state, offset(plan.poses[0], lateral=-0.8))
    assert not out.replanned
    capped = replace(RAW, replan=replace(POLICY, max_replans=0))
    state, _ = start(capped, plan)
    _, out = step(capped, state, offset(plan.poses[0], lateral=-0.8))
    assert not out.replanned


# --- status --------------------------------------------------------------------------------------


def follow_the_plan(config: TrackerConfig, plan: Plan, steps: int):
    """Feed the exact reference poses (no filter): (states, outputs) of every step."""
    state, _ = start(config, plan)
    states, outs = [], []
    refs = plan.poses
    for k in range(steps):
        state, out = step(config, state, refs[k])
        states.append(state)
        outs.append(out)
    return states, outs


def test_succeeds_at_the_horizon_then_rejects_measurements(plan):
    n = len(plan.v)
    config = replace(RAW, horizon_steps=n)  # the plan covers the horizon exactly
    states, outs = follow_the_plan(config, plan, n)
    assert [o.status for o in outs] == ["executing"] * (n - 1) + ["succeeded"]
    assert not any(o.replanned for o in outs)
    assert states[-1].status == "succeeded"
    assert states[-1].sequence == n
    np.testing.assert_allclose([o.error for o in outs], 0.0, atol=1e-9)
    with pytest.raises(InvalidParameter):
        step(config, states[-1], plan.poses[-1])


def test_default_plan_runs_to_its_end_past_a_short_horizon(plan):
    # start() plans horizon_steps - 1 follow-on steps after the transition, so the plan is at
    # least the horizon long; the session succeeds when both are done
    n = len(plan.v)
    assert n >= UKF.horizon_steps
    _, outs = follow_the_plan(RAW, plan, n)
    assert [o.status for o in outs] == ["executing"] * (n - 1) + ["succeeded"]


@pytest.mark.parametrize("status", ["succeeded", "aborted"])
def test_finished_session_rejects_measurements(plan, status):
    state, _ = start(RAW, plan)
    with pytest.raises(InvalidParameter):
        step(RAW, replace(state, status=status), plan.poses[0])


@pytest.mark.parametrize(
    "z",
    [
        [math.nan, 0.0, 1.6],
        [0.8, math.inf, 1.6],
        [0.8, 0.0, -math.inf],
        [0.8, 0.0],
        [[0.8, 0.0, 1.6]],
    ],
)
def test_bad_measurement_is_rejected(plan, z):
    state, _ = start(UKF, plan)
    with pytest.raises(InvalidParameter):
        step(UKF, state, z)


def test_gains_reach_the_law(plan):
    soft = replace(RAW, gains=ControllerGains(k1=0.1, k2=0.1, eps1=0.0, eps2=0.0))
    z = offset(plan.poses[0], lateral=-0.3)
    _, hard_out = step(RAW, start(RAW, plan)[0], z)
    _, soft_out = step(soft, start(soft, plan)[0], z)
    assert abs(soft_out.command.omega_rad_per_step - plan.omega[0]) < abs(
        hard_out.command.omega_rad_per_step - plan.omega[0]
    )


# --- a heading jump ------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["none", "svd-ukf"])
@pytest.mark.parametrize("jump_deg", [93.0, -93.0])
def test_a_heading_jump_never_commands_counter_rotating_tracks(plan, kind, jump_deg):
    # issue 8: a pose 93 deg off was answered with a turn on the spot (one wheel backwards),
    # which the machine cannot do in rock. Replanning is off, so the law itself answers the jump.
    config = replace(UKF, filter=FilterConfig(kind=kind), replan=replace(POLICY, enabled=False))
    state, _ = start(config, plan)
    state, _ = step(config, state, plan.poses[0])
    _, out = step(config, state, offset(plan.poses[1], heading=math.radians(jump_deg)))
    assert out.command.wheel_left_rad_per_step >= 0.0
    assert out.command.wheel_right_rad_per_step >= 0.0
    assert out.command.v_m_per_step >= 0.0
