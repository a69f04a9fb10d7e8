"""The SVD-UKF against filterpy's UKF, its covariance invariants, and slip estimation."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.estimation.model import (
    ROADHEADER_UKF,
    SLIP_VARIANCE,
    default_noise,
    fx,
    hx,
    initial_belief,
    measurement_noise,
    process_noise,
    slip_jacobian,
)
from planner.estimation.ukf import (
    UKFParams,
    UKFState,
    predict,
    sigma_points,
    sigma_weights,
    svd_sqrt,
    update,
)
from planner.model.errors import FilterDiverged, InvalidParameter
from planner.model.units import wrap_angle
from planner.model.vehicle import Slip, arc_step, forward_kinematics
from tests.common import VEHICLE

WHEEL_MAX = 4.7  # [rad/step] about the 0.15 rpm limit at 300 s per step


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.1 * np.eye(n)


def eigenvalues_ok(P: np.ndarray) -> bool:
    """Symmetric (exactly: the filter symmetrises), finite, PSD up to round-off."""
    if not (np.all(np.isfinite(P)) and np.array_equal(P, P.T)):
        return False
    eig = np.linalg.eigvalsh(P)
    return bool(eig[0] >= -1e-9 * max(abs(eig[-1]), 1e-300))


def noisy_run(
    seed: int, steps: int, *, noise_scale: float = 1.0
) -> Iterator[tuple[float, float, np.ndarray]]:
    """Wheel speeds [rad/step] and the UWB measurement after each step of a truth with the
    paper's slip (U[0.1, 0.35] per track per step) and UWB noise scaled by ``noise_scale``."""
    rng = np.random.default_rng(seed)
    truth = np.array([0.8, 0.0, math.radians(175.0), 0.225, 0.225])
    sigma = np.sqrt(np.diag(measurement_noise())) * noise_scale
    for _ in range(steps):
        wl, wr = rng.uniform(1.5, WHEEL_MAX, size=2)
        truth[3:] = rng.uniform(0.1, 0.35, size=2)
        truth = fx(truth, wl, wr, VEHICLE)
        z = hx(truth) + sigma * rng.normal(size=3)
        z[2] = wrap_angle(z[2])
        yield float(wl), float(wr), z


# --- sigma points --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("alpha", "beta", "kappa"), [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (1e-3, 2, 0)]
)
def test_sigma_points_reproduce_mean_and_covariance(
    alpha: float, beta: float, kappa: float
) -> None:
    rng = np.random.default_rng(1)
    n = 5
    x, P = rng.normal(size=n), random_spd(rng, n)
    params = UKFParams(alpha=alpha, beta=beta, kappa=kappa)
    X = sigma_points(x, P, params)
    Wm, Wc = sigma_weights(n, params)
    assert X.shape == (2 * n + 1, n)
    assert Wm.sum() == pytest.approx(1.0, abs=1e-15 / alpha**2)
    assert Wc.sum() == pytest.approx(2.0 - alpha**2 + beta, rel=1e-9)
    np.testing.assert_allclose(Wm @ X, x, rtol=0, atol=1e-9 / alpha**2)
    dev = X - x
    np.testing.assert_allclose(dev.T @ (Wc[:, None] * dev), P, rtol=1e-12, atol=1e-12)


def test_sigma_points_and_weights_are_filterpys_given_the_same_root() -> None:
    rng = np.random.default_rng(2)
    for alpha, beta, kappa in [(1.0, 2.0, 0.0), (0.3, 2.0, 3.0 - 5)]:
        x, P = rng.normal(size=5), random_spd(rng, 5)
        params = UKFParams(alpha=alpha, beta=beta, kappa=kappa)
        fp = MerweScaledSigmaPoints(5, alpha, beta, kappa, sqrt_method=svd_sqrt)
        np.testing.assert_array_equal(sigma_points(x, P, params), fp.sigma_points(x, P))
        Wm, Wc = sigma_weights(5, params)
        np.testing.assert_array_equal(Wm, fp.Wm)
        np.testing.assert_array_equal(Wc, fp.Wc)


def test_svd_sqrt_is_a_row_root_also_of_a_singular_covariance() -> None:
    rng = np.random.default_rng(3)
    B = rng.normal(size=(5, 3))
    P = B @ B.T  # rank 3: Cholesky's territory ends here
    A = svd_sqrt(P)
    np.testing.assert_allclose(A.T @ A, P, rtol=0, atol=1e-12)
    indefinite = np.diag([1.0, -2.0, 3.0])
    A = svd_sqrt(indefinite)  # no exception, finite: the root of |P|
    np.testing.assert_allclose(A.T @ A, np.abs(indefinite), atol=1e-12)


def test_invalid_scaling_is_rejected() -> None:
    with pytest.raises(InvalidParameter, match=r"ukf\.alpha"):
        sigma_weights(5, UKFParams(alpha=0.0))
    with pytest.raises(InvalidParameter, match=r"ukf\.kappa"):
        sigma_weights(5, UKFParams(kappa=-5.0))


# --- the roadheader model ------------------------------------------------------------------------


def test_fx_is_the_arc_step_of_forward_kinematics_with_the_state_slips() -> None:
    state = np.array([0.8, 0.0, math.radians(95.0), 0.15, 0.30])
    v, omega = forward_kinematics(3.4, 3.0, VEHICLE, Slip(0.15, 0.30))
    np.testing.assert_allclose(fx(state, 3.4, 3.0, VEHICLE)[:3], arc_step(state[:3], v, omega))
    np.testing.assert_array_equal(fx(state, 3.4, 3.0, VEHICLE)[3:], [0.15, 0.30])
    clipped = fx(np.array([0.0, 0.0, 0.0, -0.1, 1.2]), 1.0, 1.0, VEHICLE)[3:]
    np.testing.assert_array_equal(clipped, [0.0, 0.95])
    batch = np.stack([state, state + 0.01])
    np.testing.assert_allclose(fx(batch, 3.4, 3.0, VEHICLE)[1], fx(state + 0.01, 3.4, 3.0, VEHICLE))


@pytest.mark.parametrize(
    ("state", "wl", "wr"),
    [
        ([0.8, 0.0, 1.6, 0.15, 0.30], 3.4, 3.0),
        ([0.0, 1.0, -3.0, 0.2, 0.2], 3.0, 3.0),  # straight: omega = 0, the sinc series
        ([0.0, 0.0, 0.3, 0.1, 0.3], 1.0, 4.7),
    ],
)
def test_slip_jacobian_matches_central_differences(
    state: list[float], wl: float, wr: float
) -> None:
    z = np.asarray(state)
    h = 1e-6
    numeric = np.empty((3, 2))
    for j in (3, 4):
        dz = np.zeros(5)
        dz[j] = h
        diff = fx(z + dz, wl, wr, VEHICLE)[:3] - fx(z - dz, wl, wr, VEHICLE)[:3]
        numeric[:, j - 3] = wrap_angle(diff) / (2 * h)
    np.testing.assert_allclose(slip_jacobian(z, wl, wr, VEHICLE), numeric, rtol=0, atol=1e-7)


def test_default_noise_is_table_2() -> None:
    state = np.array([0.8, 0.0, 1.6, 0.225, 0.225])
    Q, R = default_noise(state, 3.4, 3.0, VEHICLE)
    np.testing.assert_allclose(R, np.diag([0.03**2, 0.03**2, math.radians(1.5) ** 2]))
    J = slip_jacobian(state, 3.4, 3.0, VEHICLE)
    np.testing.assert_allclose(Q[:3, :3], 0.25**2 / 12 * J @ J.T)
    np.testing.assert_allclose(Q, process_noise(state, 3.4, 3.0, VEHICLE))
    assert Q[3, 3] == Q[4, 4] > 0.0
    assert Q[3, 4] == 0.0
    assert np.all(Q[:3, 3:] == 0.0)


# --- against filterpy ----------------------------------------------------------------------------


def fp_mean(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
    """filterpy-style mean with a circular mean on index 2 (written independently of ours)."""
    x = np.dot(Wm, sigmas)
    x[2] = math.atan2(np.sum(Wm * np.sin(sigmas[:, 2])), np.sum(Wm * np.cos(sigmas[:, 2])))
    return x


def fp_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    y = np.subtract(a, b)
    y[2] = (y[2] + np.pi) % (2 * np.pi) - np.pi
    return y


def fp_state_add(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    y = np.add(x, dx)
    y[2] = (y[2] + np.pi) % (2 * np.pi) - np.pi
    return y


def filterpy_ukf(params: UKFParams, sqrt_method: object = None) -> UnscentedKalmanFilter:
    points = MerweScaledSigmaPoints(
        5, params.alpha, params.beta, params.kappa, sqrt_method=sqrt_method
    )
    return UnscentedKalmanFilter(
        dim_x=5,
        dim_z=3,
        dt=1.0,
        hx=hx,
        fx=lambda s, dt, **kw: fx(s, **kw),
        points=points,
        x_mean_fn=fp_mean,
        z_mean_fn=fp_mean,
        residual_x=fp_residual,
        residual_z=fp_residual,
        state_add=fp_state_add,
    )


def test_matches_filterpy_ukf_with_the_same_square_root() -> None:
    params = ROADHEADER_UKF
    ours = initial_belief([0.8, 0.0, math.radians(175.0)])
    ref = filterpy_ukf(params, sqrt_method=svd_sqrt)
    ref.x, ref.P = ours.x.copy(), ours.P.copy()
    crossed = False
    for wl, wr, z in noisy_run(seed=7, steps=50):
        Q, R = default_noise(ours.x, wl, wr, VEHICLE)
        kw = {"wheel_left_rad_per_step": wl, "wheel_right_rad_per_step": wr, "vehicle": VEHICLE}
        ours = predict(ours, fx, Q, params, **kw)
        ref.Q = Q
        ref.predict(**kw)
        np.testing.assert_allclose(ours.x, ref.x, rtol=0, atol=1e-8)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-8, atol=1e-12)
        # filterpy (2.0) redraws sigmas_f from the prior (x, P) at the end of predict and its
        # update uses those, as our update does; an older filterpy that reused the propagated
        # points would fail here rather than give a silently unlike comparison.
        np.testing.assert_allclose(
            ref.sigmas_f, sigma_points(ref.x, ref.P, params), rtol=0, atol=1e-12
        )
        ours = update(ours, z, hx, R, params)
        ref.update(z, R=R)
        np.testing.assert_allclose(ours.x, ref.x, rtol=0, atol=1e-8)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-8, atol=1e-12)
        crossed |= abs(ours.x[2]) > 3.0
    assert crossed, "the run should take the heading across +-pi to exercise the angle handling"
    assert ours.repairs == 0


# --- morbid covariances --------------------------------------------------------------------------


def morbid_belief() -> UKFState:
    """Slip states with a correlation of 1.5: symmetric but indefinite."""
    belief = initial_belief([0.8, 0.0, math.radians(95.0)])
    P = belief.P.copy()
    P[3, 4] = P[4, 3] = 1.5 * math.sqrt(P[3, 3] * P[4, 4])
    assert np.linalg.eigvalsh(P)[0] < 0.0
    return UKFState(belief.x, P, 0)


def test_cholesky_fails_on_an_indefinite_covariance_the_svd_filter_repairs_it() -> None:
    belief = morbid_belief()
    kw = {"wheel_left_rad_per_step": 3.4, "wheel_right_rad_per_step": 3.0, "vehicle": VEHICLE}
    ref = filterpy_ukf(ROADHEADER_UKF)  # filterpy's default root: scipy.linalg.cholesky
    ref.x, ref.P = belief.x.copy(), belief.P.copy()
    with pytest.raises(np.linalg.LinAlgError):
        ref.predict(**kw)

    ours = belief
    for wl, wr, z in noisy_run(seed=3, steps=10):
        Q, R = default_noise(ours.x, wl, wr, VEHICLE)
        ours = predict(ours, fx, Q, ROADHEADER_UKF, **kw)
        ours = update(ours, z, hx, R, ROADHEADER_UKF)
        assert np.all(np.isfinite(ours.x))
        assert eigenvalues_ok(ours.P)
    assert ours.repairs == 1  # the morbid start, and nothing after it


def test_cholesky_fails_on_a_singular_covariance_the_svd_root_needs_no_repair() -> None:
    belief = initial_belief([0.8, 0.0, math.radians(95.0)])
    P = belief.P.copy()
    P[4, 4] = 0.0  # right slip known exactly: singular, still a valid covariance
    kw = {"wheel_left_rad_per_step": 3.4, "wheel_right_rad_per_step": 3.0, "vehicle": VEHICLE}
    ref = filterpy_ukf(ROADHEADER_UKF)
    ref.x, ref.P = belief.x.copy(), P.copy()
    with pytest.raises(np.linalg.LinAlgError):
        ref.predict(**kw)
    Q, _ = default_noise(belief.x, 3.4, 3.0, VEHICLE)
    ours = predict(UKFState(belief.x, P, 0), fx, Q, ROADHEADER_UKF, **kw)
    assert ours.repairs == 0
    assert np.all(np.isfinite(ours.x))
    assert eigenvalues_ok(ours.P)


def test_repair_clips_negative_eigenvalues_and_never_flips_them() -> None:
    belief = morbid_belief()
    ours = predict(belief, lambda s: s, np.zeros((5, 5)), ROADHEADER_UKF)
    eig_in = np.linalg.eigvalsh(belief.P)
    eig_out = np.linalg.eigvalsh(ours.P)
    assert ours.repairs == 1
    # the negative eigenvalue goes to the floor, not to its absolute value
    assert eig_out[0] == pytest.approx(ROADHEADER_UKF.eig_floor, abs=1e-15)
    np.testing.assert_allclose(eig_out[1:], eig_in[1:], rtol=1e-9)


def test_non_finite_mean_or_covariance_raises_filter_diverged() -> None:
    belief = initial_belief([0.8, 0.0, 1.6])
    with pytest.raises(FilterDiverged, match="mean"):
        predict(belief, lambda s: np.full_like(s, np.nan), np.zeros((5, 5)), ROADHEADER_UKF)
    P = belief.P.copy()
    P[0, 0] = np.inf
    with pytest.raises(FilterDiverged, match="covariance"):
        update(UKFState(belief.x, P, 0), hx(belief.x), hx, measurement_noise(), ROADHEADER_UKF)


# --- angles --------------------------------------------------------------------------------------


def test_heading_near_pi_keeps_its_circular_mean() -> None:
    x = np.array([0.0, 0.0, np.pi - 0.01, 0.2, 0.2])
    belief = UKFState(x, np.diag([1e-4, 1e-4, 0.1**2, 1e-3, 1e-3]), 0)
    prior = predict(belief, fx, np.zeros((5, 5)), ROADHEADER_UKF, 0.0, 0.0, VEHICLE)
    assert prior.x[2] == pytest.approx(np.pi - 0.01, abs=1e-9)
    assert prior.P[2, 2] == pytest.approx(0.1**2, rel=1e-6)
    z = np.array([0.0, 0.0, -np.pi + 0.01])  # 0.02 rad away, across the wrap
    post = update(prior, z, hx, measurement_noise(), ROADHEADER_UKF)
    assert abs(wrap_angle(post.x[2] - np.pi)) < 0.011
    assert post.P[2, 2] < prior.P[2, 2]


# --- properties ----------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(1, 25),
    noise_scale=st.floats(0.05, 20.0),
    slip_walk_std=st.floats(0.0, 0.05),
)
def test_covariance_stays_symmetric_psd_and_finite(
    seed: int, steps: int, noise_scale: float, slip_walk_std: float
) -> None:
    belief = initial_belief([0.8, 0.0, math.radians(175.0)])
    for wl, wr, z in noisy_run(seed, steps, noise_scale=noise_scale):
        Q, R = default_noise(
            belief.x,
            wl,
            wr,
            VEHICLE,
            slip_walk_std=slip_walk_std,
            position_sigma_m=0.03 * noise_scale,
            heading_sigma_rad=math.radians(1.5) * noise_scale,
        )
        belief = predict(belief, fx, Q, ROADHEADER_UKF, wl, wr, VEHICLE)
        assert np.all(np.isfinite(belief.x))
        assert eigenvalues_ok(belief.P)
        belief = update(belief, z, hx, R, ROADHEADER_UKF)
        assert np.all(np.isfinite(belief.x))
        assert eigenvalues_ok(belief.P)
    # non-negative weights (alpha = 1, kappa = 0): definiteness is never lost, nothing to repair
    assert belief.repairs == 0


# --- slip estimation -----------------------------------------------------------------------------


def test_constant_slips_are_estimated_within_0_01_in_40_steps() -> None:
    true_slip = np.array([0.15, 0.30])
    truth = np.array([0.8, 0.0, math.radians(95.0), *true_slip])
    belief = initial_belief(truth[:3])  # slip guess: the planning slip 0.225 on both tracks
    assert np.all(np.abs(belief.x[3:] - true_slip) > 0.07)
    R = measurement_noise()
    for k in range(40):
        wl, wr = 3.4 + 0.8 * math.sin(0.5 * k), 3.4 - 0.8 * math.sin(0.5 * k)  # turning
        # noise-free truth: no per-step slip draw, only the (small) random walk of the mean slip
        Q = process_noise(belief.x, wl, wr, VEHICLE, slip_variance=0.0)
        belief = predict(belief, fx, Q, ROADHEADER_UKF, wl, wr, VEHICLE)
        truth = fx(truth, wl, wr, VEHICLE)
        belief = update(belief, hx(truth), hx, R, ROADHEADER_UKF)
    np.testing.assert_allclose(belief.x[3:], true_slip, rtol=0, atol=0.01)
    np.testing.assert_allclose(belief.x[:2], truth[:2], rtol=0, atol=0.01)
    assert np.all(np.sqrt(np.diag(belief.P)[3:]) < 0.01)


def test_paper_noise_estimates_the_mean_slip() -> None:
    belief = initial_belief([0.8, 0.0, math.radians(175.0)], Slip(0.1, 0.35))
    for wl, wr, z in noisy_run(seed=11, steps=60):
        Q, R = default_noise(belief.x, wl, wr, VEHICLE)
        belief = predict(belief, fx, Q, ROADHEADER_UKF, wl, wr, VEHICLE)
        belief = update(belief, z, hx, R, ROADHEADER_UKF)
    slip_sigma = np.sqrt(np.diag(belief.P)[3:])
    assert np.all(np.abs(belief.x[3:] - 0.225) < 3.0 * slip_sigma)
    assert np.all(slip_sigma < math.sqrt(SLIP_VARIANCE))
