"""The simulated machine: seeded slip and UWB noise with the paper's statistics, exact motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.model.errors import InvalidParameter
from planner.model.units import wrap_angle
from planner.model.vehicle import Slip, arc_step, forward_kinematics
from planner.sim.plant import CLEAN, NoiseModel, Plant
from tests.common import VEHICLE

START = (0.8, 0.0, math.radians(95.0))
WHEELS = [(3.0, 3.2), (3.1, 3.0), (2.5, 3.4), (3.3, 3.3), (0.0, 0.0), (3.6, 2.9)]  # [rad/step]

N_DRAWS = 20_000
"""Steps of the statistical tests; each bound below is 5 standard errors (CLT) at this size."""
Z = 5.0


def drive(plant: Plant, wheels=WHEELS) -> tuple[np.ndarray, np.ndarray, list[Slip]]:
    poses, measured, slips = [], [], []
    for wl, wr in wheels:
        poses.append(plant.step(wl, wr))
        slips.append(plant.last_slip)
        measured.append(plant.measure())
    return np.array(poses), np.array(measured), slips


def slip_draws(noise: NoiseModel, seed: int, n: int) -> np.ndarray:
    """(n, 2) slips of n steps (the wheels do not matter for the draw: standstill)."""
    plant = Plant(START, VEHICLE, noise, seed)
    out = np.empty((n, 2))
    for k in range(n):
        plant.step(0.0, 0.0)
        out[k] = plant.last_slip.left, plant.last_slip.right
    return out


def test_same_seed_gives_identical_runs():
    a = drive(Plant(START, VEHICLE, NoiseModel(), seed=7))
    b = drive(Plant(START, VEHICLE, NoiseModel(), seed=7))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] == b[2]


def test_different_seeds_give_different_runs():
    a = drive(Plant(START, VEHICLE, NoiseModel(), seed=7))
    b = drive(Plant(START, VEHICLE, NoiseModel(), seed=8))
    assert not np.array_equal(a[0], b[0])
    assert not np.array_equal(a[1], b[1])
    assert a[2] != b[2]


def test_random_slip_matches_the_uniform_distribution():
    draws = slip_draws(NoiseModel(), seed=3, n=N_DRAWS)
    lo, hi = 0.1, 0.35
    assert draws.min() >= lo
    assert draws.max() <= hi
    width = hi - lo
    var = width**2 / 12.0  # 0.25^2 / 12
    # CLT: the sample mean has std sqrt(var / n); the sample variance has std
    # sqrt((mu4 - var^2) / n) with mu4 = width^4 / 80 for a uniform distribution
    mean_tol = Z * math.sqrt(var / N_DRAWS)
    var_tol = Z * math.sqrt((width**4 / 80.0 - var**2) / N_DRAWS)
    for track in (0, 1):
        assert abs(draws[:, track].mean() - 0.225) < mean_tol
        assert abs(draws[:, track].var() - var) < var_tol
    # the two tracks and consecutive steps are independent draws (corr std ~ 1/sqrt(n))
    corr_tol = Z / math.sqrt(N_DRAWS)
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < corr_tol
    assert abs(np.corrcoef(draws[:-1, 0], draws[1:, 0])[0, 1]) < corr_tol
    # and fill the interval: both tails are reached
    assert draws.min() < lo + 0.01
    assert draws.max() > hi - 0.01


def test_random_slip_uses_the_configured_interval():
    draws = slip_draws(NoiseModel(slip_low=0.2, slip_high=0.25), seed=1, n=2000)
    assert draws.min() >= 0.2
    assert draws.max() <= 0.25
    assert draws.mean() == pytest.approx(0.225, abs=Z * 0.05 / math.sqrt(12 * 4000))


def test_measurement_noise_has_the_paper_sigmas():
    pose = np.array([12.0, -3.0, 0.3])
    plant = Plant(pose, VEHICLE, NoiseModel(slip_mode="nominal"), seed=11)
    z = np.array([plant.measure() for _ in range(N_DRAWS)])
    np.testing.assert_array_equal(plant.pose, pose)  # measuring does not move the machine
    residual = z - pose
    residual[:, 2] = wrap_angle(residual[:, 2])
    sigmas = np.array([0.03, 0.03, math.radians(1.5)])
    # CLT: the sample mean has std sigma / sqrt(n), the sample std about sigma / sqrt(2n)
    assert np.all(np.abs(residual.mean(axis=0)) < Z * sigmas / math.sqrt(N_DRAWS))
    std = residual.std(axis=0)
    assert np.all(np.abs(std / sigmas - 1.0) < Z / math.sqrt(2 * N_DRAWS))
    corr = np.corrcoef(residual.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < Z / math.sqrt(N_DRAWS))


def test_measured_heading_is_wrapped():
    plant = Plant((0.0, 0.0, math.pi - 1e-3), VEHICLE, NoiseModel(), seed=2)
    z = np.array([plant.measure() for _ in range(500)])
    assert np.all((z[:, 2] > -math.pi) & (z[:, 2] <= math.pi))
    assert np.any(z[:, 2] < 0.0)  # some measurements fell across +pi


def test_bias_mode_holds_one_draw_for_the_run():
    noise = NoiseModel(slip_mode="bias")
    plant = Plant(START, VEHICLE, noise, seed=5)
    bias = plant.mean_slip
    _, _, slips = drive(plant, WHEELS * 5)
    assert all(s == bias for s in slips)
    assert 0.1 <= bias.left <= 0.35
    assert 0.1 <= bias.right <= 0.35
    assert bias.left != bias.right
    others = {Plant(START, VEHICLE, noise, seed=s).mean_slip for s in range(6)}
    assert len(others) == 6  # a new draw per run


def test_bias_draws_are_uniform_over_runs():
    noise = NoiseModel(slip_mode="bias")
    biases = np.array(
        [(b.left, b.right) for b in (Plant(START, VEHICLE, noise, s).mean_slip for s in range(400))]
    )
    assert biases.min() >= 0.1
    assert biases.max() <= 0.35
    assert abs(biases.mean() - 0.225) < Z * math.sqrt(0.25**2 / 12 / biases.size)


def test_clean_plant_measures_exactly_and_moves_by_the_kinematics():
    plant = Plant(START, VEHICLE, CLEAN, seed=0)
    assert plant.last_slip == Slip(0.225, 0.225)
    np.testing.assert_array_equal(plant.measure(), START)
    pose = np.array(START)
    for wl, wr in WHEELS:
        v, omega = forward_kinematics(wl, wr, VEHICLE, Slip(0.225, 0.225))
        expected = arc_step(pose, v, omega)
        expected[2] = wrap_angle(expected[2])
        got = plant.step(wl, wr)
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(plant.measure(), got)
        assert plant.last_slip == Slip(0.225, 0.225)
        pose = expected


def test_clean_plant_drives_the_circle_of_the_track_speeds():
    # independent oracle: a circle of radius v / omega, from the track speeds r w (1 - i)
    plant = Plant((1.0, 2.0, 0.4), VEHICLE, CLEAN, seed=0)
    wl, wr = 3.0, 3.4
    r, B = VEHICLE.wheel_radius_m, VEHICLE.track_gauge_m
    left, right = r * wl * 0.775, r * wr * 0.775
    v, omega = (left + right) / 2, (right - left) / B
    rho = v / omega
    x = 1.0 + rho * (math.sin(0.4 + omega) - math.sin(0.4))
    y = 2.0 - rho * (math.cos(0.4 + omega) - math.cos(0.4))
    np.testing.assert_allclose(plant.step(wl, wr), [x, y, 0.4 + omega], atol=1e-12)


def test_nominal_mode_uses_the_configured_slip():
    plant = Plant(START, VEHICLE, NoiseModel(slip_mode="nominal", nominal_slip=0.3), seed=0)
    plant.step(3.0, 3.0)
    assert plant.last_slip == Slip(0.3, 0.3)
    assert plant.mean_slip == Slip(0.3, 0.3)


def test_returned_pose_is_a_copy():
    plant = Plant(START, VEHICLE, CLEAN, seed=0)
    got = plant.step(3.0, 3.0)
    got[:] = 0.0
    assert plant.pose[1] > 0.0
    z = plant.measure()
    z[:] = 0.0
    assert plant.pose[1] > 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"slip_mode": "sticky"},
        {"slip_low": -0.1},
        {"slip_low": 0.3, "slip_high": 0.2},
        {"position_sigma_m": -0.01},
        {"nominal_slip": 1.0},
    ],
)
def test_bad_noise_models_are_rejected(kwargs):
    with pytest.raises(InvalidParameter):
        NoiseModel(**kwargs)
