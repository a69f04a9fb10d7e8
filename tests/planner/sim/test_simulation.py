"""Closed-loop simulation: convergence metric, the paper's scenarios, slip estimation, summaries."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.control.config import FilterConfig
from planner.control.tracking import start, step
from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import PlanRequest, Pose
from planner.sim.plant import NoiseModel, Plant
from planner.sim.scenarios import scenario
from planner.sim.simulation import (
    ConvergenceBand,
    SimulationConfig,
    SimulationResult,
    converged_step,
    initial_plan_for,
    run_seeds,
    simulate,
    summarise,
    tracker_config,
    true_start,
)

BAND = ConvergenceBand(lateral_m=0.05, heading_rad=0.01)


def errors_from(lateral, heading=None) -> np.ndarray:
    lateral = np.asarray(lateral, dtype=float)
    e = np.zeros((lateral.size, 3))
    e[:, 0] = 7.0  # the along error plays no part
    e[:, 1] = lateral
    e[:, 2] = 0.0 if heading is None else heading
    return e


# --- converged_step on hand-made series ----------------------------------------------------------
# The returned step is the one that completes the first window whose mean stays in the band from
# then on (1-based), as the implementation's comment says.


def test_converged_from_the_first_window():
    assert converged_step(errors_from(np.zeros(10)), BAND, window=5) == 5
    assert converged_step(errors_from(np.full(8, 0.049)), BAND, window=3) == 3
    edge = ConvergenceBand(lateral_m=0.0625, heading_rad=0.01)  # binary fractions: exact means
    assert converged_step(errors_from(np.full(5, -0.0625)), edge, window=5) == 5  # inclusive


def test_never_converging_is_none():
    assert converged_step(errors_from(np.ones(12)), BAND, window=5) is None
    # inside for a while, but out again at the end
    lateral = np.r_[np.zeros(8), np.ones(4)]
    assert converged_step(errors_from(lateral), BAND, window=3) is None
    # fewer steps than one window
    assert converged_step(errors_from(np.zeros(4)), BAND, window=5) is None


def test_converged_after_an_initial_error():
    # steps 1-3 are 1 m off: windows of 2 end inside from step 5 (steps 4 and 5)
    lateral = np.r_[np.ones(3), np.zeros(7)]
    assert converged_step(errors_from(lateral), BAND, window=2) == 5
    # windows of 5 see the error until the window of steps 4-8
    assert converged_step(errors_from(lateral), BAND, window=5) == 8
    # the mean, not every step: one 0.2 m step among zeros is a 0.04 m mean over 5
    lateral = np.r_[np.ones(3), np.zeros(3), 0.2, np.zeros(5)]
    assert converged_step(errors_from(lateral), BAND, window=5) == 8


def test_converged_uses_the_last_exit_from_the_band():
    lateral = np.r_[np.zeros(6), 1.0, np.zeros(6)]  # a spike at step 7
    assert converged_step(errors_from(lateral), BAND, window=2) == 9


def test_heading_and_sign_count():
    heading = np.r_[-0.5 * np.ones(4), np.zeros(6)]
    assert converged_step(errors_from(np.zeros(10), heading), BAND, window=3) == 7
    lateral = np.r_[-np.ones(4), np.zeros(6)]  # |lateral|: a negative error is still an error
    assert converged_step(errors_from(lateral), BAND, window=3) == 7


# --- the paper's trajectory 1 without noise ------------------------------------------------------


@pytest.fixture(scope="module")
def clean_run() -> SimulationResult:
    return simulate(scenario("traj1-clean"))


def test_traj1_clean_converges_within_14_steps(clean_run):
    """The paper reports 13 steps; our worked example is harder (1.2 m off and heading 5 deg
    away, so the plan turns at its limit for the first steps and the controller has 0.6
    deg/step to remove the 2 deg start error). 14 is the measured floor over a gain and margin
    grid (docs/tracking.md); a regression beyond it fails here."""
    m = clean_run.metrics
    assert m.converged_step is not None
    assert m.converged_step <= 14, f"converged_step = {m.converged_step}"


def test_traj1_clean_tracking_errors_end_near_zero(clean_run):
    last = clean_run.steps[-1].true_error
    assert abs(last[1]) < 0.01, f"final lateral error {last[1]:.4g} m"
    assert abs(math.degrees(last[2])) < 0.1, f"final heading error {math.degrees(last[2]):.4g} deg"
    assert abs(last[0]) < 0.01, f"final along error {last[0]:.4g} m"


def test_traj1_clean_has_no_noise_anywhere(clean_run):
    for s in clean_run.steps:
        np.testing.assert_array_equal(s.measured_pose, s.true_pose)
        np.testing.assert_array_equal(s.estimate, s.true_pose)
        assert s.true_slip == clean_run.steps[0].true_slip


# --- reproducibility -----------------------------------------------------------------------------

SHORT = scenario("traj1-noisy-svdukf", steps=12)


@pytest.fixture(scope="module")
def short_plan() -> Plan:
    return initial_plan_for(SHORT)


def test_same_seed_gives_identical_metrics(short_plan):
    a = simulate(replace(SHORT, seed=5), short_plan)
    b = simulate(replace(SHORT, seed=5))  # planning the start again changes nothing
    assert a.metrics == b.metrics
    for sa, sb in zip(a.steps, b.steps, strict=True):
        np.testing.assert_array_equal(sa.measured_pose, sb.measured_pose)
        np.testing.assert_array_equal(sa.estimate, sb.estimate)
        assert sa.output.command == sb.output.command


def test_different_seeds_give_different_runs(short_plan):
    a = simulate(replace(SHORT, seed=5), short_plan)
    b = simulate(replace(SHORT, seed=6), short_plan)
    assert a.metrics != b.metrics
    assert not np.array_equal(a.steps[0].measured_pose, b.steps[0].measured_pose)


def test_run_seeds_is_simulate_per_seed(short_plan):
    seen: list[int] = []
    results = run_seeds(SHORT, [3, 1], on_result=lambda r: seen.append(r.config.seed))
    assert seen == [3, 1]
    assert [r.config.seed for r in results] == [3, 1]
    for r in results:
        assert r.metrics == simulate(replace(SHORT, seed=r.config.seed), short_plan).metrics


# --- slip estimation -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_slip_bias_estimate_converges_to_the_plant_bias(seed):
    cfg = scenario("slip-bias", seed=seed)
    result = simulate(cfg)
    # the bias is the plant's first draw from its seed: recreate it independently
    bias = Plant((0.0, 0.0, 0.0), cfg.request.vehicle, cfg.noise, seed).mean_slip
    assert all(s.true_slip == bias for s in result.steps)
    est = result.steps[-1].output.slip
    assert abs(est.left - bias.left) < 0.02, (est, bias)
    assert abs(est.right - bias.right) < 0.02, (est, bias)
    assert result.metrics.slip_error == pytest.approx(
        max(abs(est.left - bias.left), abs(est.right - bias.right))
    )


def test_constant_off_nominal_slip_is_estimated_without_noise():
    cfg = scenario(
        "traj1-clean",
        filter=FilterConfig(kind="svd-ukf"),
        noise=NoiseModel(slip_mode="nominal", nominal_slip=0.3, measurement_noise=False),
    )
    result = simulate(cfg)
    slips = np.array([(s.output.slip.left, s.output.slip.right) for s in result.steps])
    assert np.all(slips[0] == 0.225)  # starts from the planning slip
    assert np.all(np.abs(slips[-5:] - 0.3) < 0.01), slips[-5:]
    # and gets closer on the whole: the last error is a fraction of the first
    assert np.all(np.abs(slips[-1] - 0.3) < 0.25 * np.abs(slips[0] - 0.3))


# --- filter covariance over random seeds ---------------------------------------------------------


def psd_ok(P: np.ndarray) -> bool:
    if not np.all(np.isfinite(P)) or not np.array_equal(P, P.T):
        return False
    eig = np.linalg.eigvalsh(P)
    return bool(eig[0] >= -1e-9 * max(abs(eig[-1]), 1e-300))


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_filter_covariance_stays_finite_symmetric_psd(short_plan, seed):
    cfg = replace(SHORT, seed=seed)
    tc = tracker_config(cfg)
    state, _ = start(tc, short_plan)
    plant = Plant(cfg.request.start.as_tuple(), cfg.request.vehicle, cfg.noise, seed)
    measured = []
    for _ in range(cfg.steps):
        z = plant.measure()
        measured.append(z)
        state, out = step(tc, state, z)
        assert state.belief_cov is not None
        P = np.array(state.belief_cov)
        assert P.shape == (5, 5)
        assert psd_ok(P), np.linalg.eigvalsh(P)
        assert np.all(np.isfinite(out.estimate))
        plant.step(out.command.wheel_left_rad_per_step, out.command.wheel_right_rad_per_step)
        if state.status != "executing":
            break
    # the simulator runs the same loop and reports the filter's repairs
    result = simulate(cfg, short_plan)
    np.testing.assert_array_equal([s.measured_pose for s in result.steps], measured)
    assert isinstance(result.metrics.filter_repairs, int)
    assert result.metrics.filter_repairs == state.repairs >= 0


# --- summarise -----------------------------------------------------------------------------------


def test_summarise_matches_numpy(short_plan):
    runs = run_seeds(SHORT, [0, 1, 2])
    metrics = [
        replace(r.metrics, converged_step=c) for r, c in zip(runs, [7, None, 12], strict=True)
    ]
    summary = summarise(metrics)
    core = {
        "converged_step",
        "residual_lateral_m",
        "residual_along_m",
        "residual_heading_deg",
        "mean_step_m",
        "rms_lateral_m",
        "derived_area_m2",
        "replans",
    }
    assert core <= set(summary)
    for name, got in summary.items():
        if name == "converged_share":
            continue
        values = np.array([v for m in metrics if (v := getattr(m, name)) is not None], float)
        worst = values.min() if name == "mean_step_m" else values.max()  # a short step is bad
        assert got.count == values.size, name
        assert got.mean == pytest.approx(np.mean(values), rel=1e-12, abs=1e-15), name
        assert got.std == pytest.approx(np.std(values), rel=1e-9, abs=1e-15), name
        assert got.worst == worst, name
    cs = summary["converged_step"]
    assert (cs.mean, cs.std, cs.worst, cs.count) == (9.5, 2.5, 12.0, 2)
    share = summary["converged_share"]
    assert share.mean == pytest.approx(2 / 3)
    assert share.count == 3


def test_summarise_of_runs_that_never_converged(short_plan):
    runs = run_seeds(SHORT, [0])
    cs = summarise([replace(runs[0].metrics, converged_step=None)] * 2)
    assert math.isnan(cs["converged_step"].mean)
    assert cs["converged_step"].count == 0
    assert cs["converged_share"].mean == 0.0


# --- size and domain bounds of a run ------------------------------------------------------------

_WORKED = PlanRequest(start=Pose(0.8, 0.0, math.radians(95.0)))
"""1.2 m left of the centre line x = 2 of a 5 m corridor, heading 5 deg off it."""


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"steps": 0}, "max_steps"),
        ({"start_offset": (10.0, 0.0, 0.0)}, "start_offset.lateral_m"),  # 11 m out
        ({"start_offset": (-4.0, 0.0, 0.0)}, "start_offset.lateral_m"),  # 2.8 m right
        ({"start_offset": (0.0, 0.0, math.radians(91.0))}, "start_offset.heading_deg"),
        ({"start_offset": (0.0, math.nan, 0.0)}, "start_offset.along_m"),
    ],
)
def test_a_run_out_of_bounds_names_the_wire_field(overrides: dict[str, object], field: str) -> None:
    with pytest.raises(InvalidParameter) as info:
        SimulationConfig(_WORKED, **overrides)  # type: ignore[arg-type]
    assert info.value.field == field


def test_offsets_that_keep_the_machine_in_the_corridor_are_taken() -> None:
    for offset in ((1.3, 0.0, math.radians(30.0)), (-3.7, 10.0, -math.radians(30.0))):
        config = SimulationConfig(_WORKED, start_offset=offset)
        d = float(config.request.roadway.to_road(true_start(config)[:2])[1])
        assert abs(d) <= config.request.roadway.half_width_m
    # a start already outside the corridor may be simulated as planned, but not moved farther
    far = PlanRequest(start=Pose(-2.0, 0.0, math.radians(90.0)))  # 4 m left
    SimulationConfig(far, start_offset=(0.0, 5.0, 0.0))
    with pytest.raises(InvalidParameter):
        SimulationConfig(far, start_offset=(0.5, 0.0, 0.0))
