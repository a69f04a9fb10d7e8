"""Unscented Kalman filter with an SVD square root, as pure functions (the paper's section 5).

The filter state is a ``UKFState`` (mean, covariance, repair count) and the hyper-parameters a
``UKFParams``; ``predict`` and ``update`` take a state and return a new one, as dynamax writes its
UKF. Sigma points and weights follow van der Merwe's scaled form with filterpy's conventions
(``MerweScaledSigmaPoints``): ``lambda = alpha^2 (n + kappa) - n``, points ordered
``x, x + A[0..n-1], x - A[0..n-1]`` where the rows ``A[k]`` come from ``sqrt_fn((lambda + n) P)``
with ``A.T @ A == (lambda + n) P``.

The default square root is the SVD one, ``P = U S V^T -> (U sqrt(S))^T``: it exists for a singular
("morbid") covariance, where a Cholesky factor fails. A covariance that has lost positive
semi-definiteness beyond round-off is repaired by clipping its eigenvalues up to a floor tied to the
step's process noise (``repair_floor``) and the repair is counted in ``UKFState.repairs``; a
covariance that is asymmetric beyond round-off is symmetrised and counted in
``UKFState.symmetrisations``; a non-finite mean or covariance raises ``FilterDiverged``.

``innovation`` is the one place the measurement is compared with the prior (residual, its
covariance ``S`` and the cross-covariance); ``update`` is ``condition(prior, innovation(...))``, so
a caller can gate the innovation (``mahalanobis``) before it is fused.

Models are vectorised: ``fx`` and ``hx`` map a batch of states of shape ``(..., n)`` to shape
``(..., n)`` and ``(..., m)``, so that all sigma points go through the model in one call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planner.model.errors import FilterDiverged, InvalidParameter
from planner.model.units import FloatArray, wrap_angle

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
    """An eigenvalue below ``-psd_rtol * max|eigenvalue|``, or an asymmetry above
    ``psd_rtol * max|P|``, is beyond round-off: repair (and count)."""
    eig_floor: float = 1e-12
    """Last-resort floor a repaired eigenvalue is clipped up to [state units^2], used only when
    no process noise is known (``repair_floor`` of a zero Q, or ``update`` without a floor)."""
    repair_floor_fraction: float = 0.1
    """A repaired direction keeps at least this fraction of one step's process noise in it
    (``repair_floor``), so a repair never makes the filter near-certain about it."""


class UKFState(NamedTuple):
    """Gaussian belief of the filter."""

    x: FloatArray
    """Mean, shape (n,)."""
    P: FloatArray
    """Covariance, shape (n, n), symmetric."""
    repairs: int = 0
    """How many times a covariance was repaired (eigenvalues clipped) so far."""
    symmetrisations: int = 0
    """How many times a covariance was asymmetric beyond round-off and symmetrised so far."""


class Innovation(NamedTuple):
    """The measurement against the prior's prediction of it (``innovation``)."""

    y: FloatArray
    """Residual ``z - h(x)``, shape (m,), angles wrapped."""
    S: FloatArray
    """Its covariance, shape (m, m): the unscented spread of ``h`` plus ``R``."""
    Pxz: FloatArray
    """State-measurement cross-covariance, shape (n, m)."""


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


def repair_floor(Q: ArrayLike, params: UKFParams) -> FloatArray:
    """Per-state variance floor (n,) of a repair: ``repair_floor_fraction * Q_ii``.

    A state without process noise of its own gets the fraction of the smallest positive
    diagonal of ``Q`` (a numerical floor, not a belief); a ``Q`` without any positive diagonal
    gives ``eig_floor`` everywhere.

    >>> repair_floor(np.diag([4e-3, 1e-3, 0.0]), UKFParams()).tolist()
    [0.0004, 0.0001, 0.0001]
    """
    d = np.diag(np.asarray(Q, dtype=float)).copy()
    positive = d[d > 0.0]
    if positive.size == 0:
        return np.full(d.shape, params.eig_floor)
    d[~(d > 0.0)] = positive.min()
    floor: FloatArray = np.maximum(params.repair_floor_fraction * d, params.eig_floor)
    return floor


def repaired(state: UKFState, params: UKFParams, floor: ArrayLike | None = None) -> UKFState:
    """The state with a symmetric, positive semi-definite covariance.

    ``P`` is always symmetrised; an asymmetry beyond round-off (``psd_rtol * max|P|``) is
    counted in ``symmetrisations``. Eigenvalues below ``-psd_rtol * max|eigenvalue|`` (lost
    definiteness beyond round-off) are clipped up to the floor of their direction and
    ``repairs`` is incremented; signs are never flipped. The floor of an eigenvector ``v`` is
    ``v^T diag(floor) v`` for a per-state ``floor`` (n,) (``repair_floor`` of the step's Q),
    else ``eig_floor``.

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
    scale = float(np.max(np.abs(P))) if P.size else 0.0
    symmetrisations = state.symmetrisations + int(
        float(np.max(np.abs(P - P.T))) > params.psd_rtol * scale
    )
    P = 0.5 * (P + P.T)
    eig, vec = np.linalg.eigh(P)
    if eig[0] >= -params.psd_rtol * max(abs(eig[0]), abs(eig[-1])):
        return UKFState(x, P, state.repairs, symmetrisations)
    if floor is None:
        lows = np.full(eig.shape, params.eig_floor)
    else:
        lows = (vec * vec).T @ np.asarray(floor, dtype=float)  # v_k^T diag(floor) v_k
    clipped = (vec * np.maximum(eig, lows)) @ vec.T
    return UKFState(x, 0.5 * (clipped + clipped.T), state.repairs + 1, symmetrisations)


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
        ``Q``, symmetric and positive semi-definite (repairs floored by ``repair_floor(Q)``).
    """
    n = np.asarray(state.x).shape[0]
    Q_arr = np.asarray(Q, dtype=float)
    _check_square("ukf.Q", Q_arr, n)
    floor = repair_floor(Q_arr, params)
    state = repaired(state, params, floor)
    Wm, Wc = sigma_weights(n, params)
    propagated = np.asarray(
        fx(sigma_points(state.x, state.P, params), *fx_args, **fx_kwargs), dtype=float
    )
    if propagated.shape != (2 * n + 1, n):
        raise InvalidParameter("ukf.fx", f"returned shape {propagated.shape}, not {(2 * n + 1, n)}")
    x, P = unscented_transform(propagated, Wm, Wc, Q_arr, params.angle_states)
    return repaired(UKFState(x, P, state.repairs, state.symmetrisations), params, floor)


def innovation(
    state: UKFState,
    z: ArrayLike,
    hx: Callable[[FloatArray], FloatArray],
    R: ArrayLike,
    params: UKFParams,
) -> Innovation:
    """The measurement ``z`` against the prior's prediction of it: residual, ``S`` and ``Pxz``.

    The sigma points are drawn afresh from the prior ``(x, P)`` (``P`` includes ``Q``) rather than
    reusing the propagated ones, so that they carry the process noise too.

    Parameters
    ----------
    state : UKFState
        Prior, as returned by ``predict`` (symmetric, positive semi-definite).
    z : array, shape (m,)
        Measurement.
    hx : callable ``hx(states)``
        Measurement model, vectorised: shape (..., n) to (..., m).
    R : array, shape (m, m)
        Measurement noise covariance.
    params : UKFParams

    Returns
    -------
    Innovation
        ``y = z - h(x)`` (wrapped on ``angle_measurements``), ``S`` (m, m), ``Pxz`` (n, m).
    """
    x, P = np.asarray(state.x, dtype=float), np.asarray(state.P, dtype=float)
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
    return Innovation(residual(z_arr, z_pred, params.angle_measurements), S, Pxz)


def mahalanobis(inn: Innovation) -> float:
    """The innovation's Mahalanobis distance ``sqrt(y^T S^-1 y)`` [1].

    >>> y, S = np.array([3.0, 0.0]), np.diag([4.0, 1.0])
    >>> mahalanobis(Innovation(y, S, np.zeros((2, 2))))
    1.5
    """
    d2 = float(inn.y @ np.linalg.solve(inn.S, inn.y))
    return float(np.sqrt(max(d2, 0.0)))


def condition(
    state: UKFState, inn: Innovation, params: UKFParams, floor: ArrayLike | None = None
) -> UKFState:
    """Fuse an innovation of ``state`` (``innovation(state, ...)``) into it: the posterior.

    ``floor`` is the per-state repair floor (``repair_floor`` of the step's Q); angle states
    of the mean are wrapped to (-pi, pi].
    """
    x, P = np.asarray(state.x, dtype=float), np.asarray(state.P, dtype=float)
    K = np.linalg.solve(inn.S, inn.Pxz.T).T  # Pxz S^-1, S symmetric
    x_post = x + K @ inn.y
    if params.angle_states:
        idx = list(params.angle_states)
        x_post[idx] = wrap_angle(x_post[idx])
    post = UKFState(x_post, P - K @ inn.S @ K.T, state.repairs, state.symmetrisations)
    return repaired(post, params, floor)


def update(
    state: UKFState,
    z: ArrayLike,
    hx: Callable[[FloatArray], FloatArray],
    R: ArrayLike,
    params: UKFParams,
    floor: ArrayLike | None = None,
) -> UKFState:
    """Condition the prior on the measurement ``z``: ``condition(prior, innovation(prior, ...))``.

    The parameters are those of ``innovation`` (an indefinite prior covariance is repaired
    first) and ``floor`` that of ``condition`` (``eig_floor`` if not given). Returns the
    posterior ``UKFState``, angle states of the mean wrapped to (-pi, pi].
    """
    state = repaired(state, params, floor)
    return condition(state, innovation(state, z, hx, R, params), params, floor)
