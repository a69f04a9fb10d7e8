"""Unscented Kalman filter with an SVD square root, as pure functions (the paper's section 5).

The filter state is a ``UKFState`` (mean, covariance, repair count) and the hyper-parameters a
``UKFParams``; ``predict`` and ``update`` take a state and return a new one, as dynamax writes its
UKF. Sigma points and weights follow van der Merwe's scaled form with filterpy's conventions
(``MerweScaledSigmaPoints``): ``lambda = alpha^2 (n + kappa) - n``, points ordered
``x, x + A[0..n-1], x - A[0..n-1]`` where the rows ``A[k]`` come from ``sqrt_fn((lambda + n) P)``
with ``A.T @ A == (lambda + n) P``.

The default square root is the SVD one, ``P = U S V^T -> (U sqrt(S))^T``: it exists for a singular
("morbid") covariance, where a Cholesky factor fails. A covariance that has lost positive
semi-definiteness beyond round-off is repaired by clipping its eigenvalues to a small floor and the
repair is counted in ``UKFState.repairs``; a non-finite mean or covariance raises
``FilterDiverged``.

Models are vectorised: ``fx`` and ``hx`` map a batch of states of shape ``(..., n)`` to shape
``(..., n)`` and ``(..., m)``, so that all sigma points go through the model in one call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planner.errors import FilterDiverged, InvalidParameter
from planner.roadway import wrap_angle
from planner.vehicle import FloatArray

SqrtFn = Callable[[FloatArray], FloatArray]
"""A matrix square root in row form: ``A = sqrt_fn(M)`` with ``A.T @ A == M``."""


def svd_sqrt(M: ArrayLike) -> FloatArray:
    """Row-form square root from the SVD: ``M = U S V^T -> A = (U sqrt(S))^T``.

    For a symmetric positive semi-definite ``M`` (singular included), ``A.T @ A == M`` and the
    rows of ``A`` are the sigma-point offsets, the orientation of the upper Cholesky factor that
    filterpy uses row-wise. It never fails on a singular or indefinite matrix; for a symmetric
    indefinite ``M`` it is the root of ``|M| = U S U^T``, which is why the filter repairs such a
    covariance before drawing sigma points.

    Parameters
    ----------
    M : array, shape (n, n)

    Returns
    -------
    array, shape (n, n)

    >>> A = svd_sqrt([[4.0, 0.0], [0.0, 0.0]])
    >>> (A.T @ A).tolist()
    [[4.0, 0.0], [0.0, 0.0]]
    """
    U, s, _ = np.linalg.svd(np.asarray(M, dtype=float))
    root: FloatArray = np.sqrt(s)[:, None] * U.T
    return root


class UKFParams(NamedTuple):
    """Hyper-parameters of the scaled unscented transform and of the angle handling.

    The defaults ``alpha = 1, beta = 2, kappa = 0`` give ``lambda = 0``: every covariance weight
    is non-negative, so the unscented covariance is positive semi-definite by construction.
    """

    alpha: float = 1.0
    """Spread of the sigma points around the mean, > 0."""
    beta: float = 2.0
    """Prior knowledge of the distribution; 2 is optimal for a Gaussian."""
    kappa: float = 0.0
    """Secondary scaling; ``alpha^2 (n + kappa)`` must be > 0."""
    sqrt_fn: SqrtFn = svd_sqrt
    """Row-form matrix square root (``A.T @ A == M``)."""
    angle_states: tuple[int, ...] = ()
    """Indices of the state that are angles [rad]: circular mean, wrapped residuals."""
    angle_measurements: tuple[int, ...] = ()
    """Indices of the measurement that are angles [rad]."""
    psd_rtol: float = 1e-9
    """An eigenvalue below ``-psd_rtol * max|eigenvalue|`` is beyond round-off: repair."""
    eig_floor: float = 1e-12
    """Eigenvalue a repaired covariance is clipped up to [state units^2]."""


class UKFState(NamedTuple):
    """Gaussian belief of the filter."""

    x: FloatArray
    """Mean, shape (n,)."""
    P: FloatArray
    """Covariance, shape (n, n), symmetric."""
    repairs: int = 0
    """How many times a covariance was repaired (eigenvalues clipped) so far."""


def scaling(n: int, params: UKFParams) -> float:
    """``lambda = alpha^2 (n + kappa) - n``; raises InvalidParameter unless ``lambda + n > 0``."""
    if not params.alpha > 0.0:
        raise InvalidParameter("ukf.alpha", f"must be > 0, got {params.alpha!r}")
    lam = params.alpha**2 * (n + params.kappa) - n
    if not lam + n > 0.0:
        raise InvalidParameter("ukf.kappa", f"alpha^2 (n + kappa) must be > 0, got {lam + n!r}")
    return lam


def sigma_weights(n: int, params: UKFParams) -> tuple[FloatArray, FloatArray]:
    """Mean and covariance weights ``(Wm, Wc)``, each of shape (2n+1,), as filterpy computes them.

    >>> Wm, Wc = sigma_weights(2, UKFParams())
    >>> float(Wm.sum()), Wc.tolist()
    (1.0, [2.0, 0.25, 0.25, 0.25, 0.25])
    """
    lam = scaling(n, params)
    c = 0.5 / (n + lam)
    Wm = np.full(2 * n + 1, c)
    Wc = np.full(2 * n + 1, c)
    Wm[0] = lam / (n + lam)
    Wc[0] = lam / (n + lam) + (1.0 - params.alpha**2 + params.beta)
    return Wm, Wc


def sigma_points(x: ArrayLike, P: ArrayLike, params: UKFParams) -> FloatArray:
    """Scaled sigma points of ``(x, P)``, ordered ``x, x + A[k], x - A[k]`` (k = 0..n-1).

    Parameters
    ----------
    x : array, shape (n,)
    P : array, shape (n, n)

    Returns
    -------
    array, shape (2n+1, n)
    """
    mean = np.asarray(x, dtype=float)
    n = mean.shape[0]
    lam = scaling(n, params)
    A = np.asarray(params.sqrt_fn((lam + n) * np.asarray(P, dtype=float)), dtype=float)
    return np.concatenate([mean[None, :], mean + A, mean - A], axis=0)


def weighted_mean(points: FloatArray, Wm: FloatArray, angles: Sequence[int] = ()) -> FloatArray:
    """Weighted mean of points (k, d), circular (``atan2`` of the weighted sines and cosines)
    on the ``angles`` columns; returns shape (d,)."""
    mean: FloatArray = Wm @ points
    if angles:
        idx = list(angles)
        a = points[:, idx]
        mean[idx] = np.arctan2(Wm @ np.sin(a), Wm @ np.cos(a))
    return mean


def residual(a: ArrayLike, b: ArrayLike, angles: Sequence[int] = ()) -> FloatArray:
    """``a - b`` over the last axis, wrapped to (-pi, pi] on the ``angles`` indices."""
    d: FloatArray = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if angles:
        idx = list(angles)
        d[..., idx] = wrap_angle(d[..., idx])
    return d


def unscented_transform(
    points: FloatArray,
    Wm: FloatArray,
    Wc: FloatArray,
    noise: FloatArray,
    angles: Sequence[int] = (),
) -> tuple[FloatArray, FloatArray]:
    """Mean (d,) and covariance (d, d) of transformed sigma points (2n+1, d), plus ``noise``."""
    mean = weighted_mean(points, Wm, angles)
    dev = residual(points, mean, angles)
    return mean, dev.T @ (Wc[:, None] * dev) + noise


def repaired(state: UKFState, params: UKFParams) -> UKFState:
    """The state with a symmetric, positive semi-definite covariance.

    Eigenvalues below ``-psd_rtol * max|eigenvalue|`` (lost definiteness beyond round-off) are
    clipped up to ``eig_floor`` and ``repairs`` is incremented; signs are never flipped.

    Raises
    ------
    FilterDiverged
        If the mean or the covariance is not finite.
    """
    x, P = np.asarray(state.x, dtype=float), np.asarray(state.P, dtype=float)
    if not np.all(np.isfinite(x)):
        raise FilterDiverged(f"non-finite state mean {x.tolist()}")
    if not np.all(np.isfinite(P)):
        raise FilterDiverged("non-finite state covariance")
    P = 0.5 * (P + P.T)
    eig, vec = np.linalg.eigh(P)
    if eig[0] >= -params.psd_rtol * max(abs(eig[0]), abs(eig[-1])):
        return UKFState(x, P, state.repairs)
    clipped = (vec * np.maximum(eig, params.eig_floor)) @ vec.T
    return UKFState(x, 0.5 * (clipped + clipped.T), state.repairs + 1)


def _check_square(name: str, M: FloatArray, n: int) -> None:
    if M.shape != (n, n):
        raise InvalidParameter(name, f"expected shape ({n}, {n}), got {M.shape}")


def predict(
    state: UKFState,
    fx: Callable[..., FloatArray],
    Q: ArrayLike,
    params: UKFParams,
    *fx_args: object,
    **fx_kwargs: object,
) -> UKFState:
    """Propagate the belief through ``fx``: the prior of the next step.

    Parameters
    ----------
    state : UKFState
        Posterior of this step; an indefinite covariance is repaired first.
    fx : callable ``fx(states, *fx_args, **fx_kwargs)``
        Transition, vectorised: shape (..., n) to (..., n); the extra arguments are passed on.
    Q : array, shape (n, n)
        Process noise covariance of the step.
    params : UKFParams

    Returns
    -------
    UKFState
        Mean with circular mean on ``angle_states``; covariance from wrapped residuals plus
        ``Q``, symmetric and positive semi-definite.
    """
    state = repaired(state, params)
    n = state.x.shape[0]
    Q_arr = np.asarray(Q, dtype=float)
    _check_square("ukf.Q", Q_arr, n)
    Wm, Wc = sigma_weights(n, params)
    propagated = np.asarray(
        fx(sigma_points(state.x, state.P, params), *fx_args, **fx_kwargs), dtype=float
    )
    if propagated.shape != (2 * n + 1, n):
        raise InvalidParameter("ukf.fx", f"returned shape {propagated.shape}, not {(2 * n + 1, n)}")
    x, P = unscented_transform(propagated, Wm, Wc, Q_arr, params.angle_states)
    return repaired(UKFState(x, P, state.repairs), params)


def update(
    state: UKFState,
    z: ArrayLike,
    hx: Callable[[FloatArray], FloatArray],
    R: ArrayLike,
    params: UKFParams,
) -> UKFState:
    """Condition the prior on the measurement ``z``.

    The sigma points are drawn afresh from the prior ``(x, P)`` (``P`` includes ``Q``) rather than
    reusing the propagated ones, so that they carry the process noise too.

    Parameters
    ----------
    state : UKFState
        Prior, as returned by ``predict``.
    z : array, shape (m,)
        Measurement.
    hx : callable ``hx(states)``
        Measurement model, vectorised: shape (..., n) to (..., m).
    R : array, shape (m, m)
        Measurement noise covariance.
    params : UKFParams

    Returns
    -------
    UKFState
        Posterior; angle states of the mean wrapped to (-pi, pi].
    """
    state = repaired(state, params)
    x, P = state.x, state.P
    n = x.shape[0]
    z_arr = np.asarray(z, dtype=float)
    m = z_arr.shape[0]
    R_arr = np.asarray(R, dtype=float)
    _check_square("ukf.R", R_arr, m)
    Wm, Wc = sigma_weights(n, params)
    points = sigma_points(x, P, params)
    measured = np.asarray(hx(points), dtype=float)
    if measured.shape != (2 * n + 1, m):
        raise InvalidParameter("ukf.hx", f"returned shape {measured.shape}, not {(2 * n + 1, m)}")
    z_pred, S = unscented_transform(measured, Wm, Wc, R_arr, params.angle_measurements)
    dx = residual(points, x, params.angle_states)
    dz = residual(measured, z_pred, params.angle_measurements)
    Pxz = dx.T @ (Wc[:, None] * dz)  # (n, m)
    K = np.linalg.solve(S, Pxz.T).T  # Pxz S^-1, S symmetric
    x_post = x + K @ residual(z_arr, z_pred, params.angle_measurements)
    if params.angle_states:
        idx = list(params.angle_states)
        x_post[idx] = wrap_angle(x_post[idx])
    return repaired(UKFState(x_post, P - K @ S @ K.T, state.repairs), params)
