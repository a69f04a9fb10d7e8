"""Exact-area refinement: improve the NLP's plan on the exact shapely derived area itself.

The NLP (planner/planning/nlp.py) minimises a smooth surrogate of the derived area; its plan is a
good start but not a minimum of the exact metric (docs/model.md, "Exact-area refinement"). This
module runs a feasible-direction method in the transition controls ``x = (v, omega)``:

- the gradient of the exact derived area (``geometry.score`` of the transition and its
  follow-on steps) by forward finite differences, one score per control;
- Rosen's gradient projection onto the limits that are active: the step and turn bounds, the
  turn change (follow-on step included), the wheel speeds, and the terminal tolerances
  (linearised; their Jacobian is analytic, of the arc rollout); a limit whose multiplier says
  the area falls by leaving it is released;
- a projected BFGS step (the quasi-Newton step in the null space of the active limits), the
  longest the linear limits allow and within a trust radius, then a Newton correction of the
  end offset back into its tolerance, a full re-simulation and check (``planning.violations``)
  and the exact score; a step that is not strictly better shrinks the radius, and when none
  is, the projected gradient is tried once from the same point before the method stops.

Every loop is bounded by counts (``RefineBudget``), never by time, so the same plan always
refines to the same plan. The caller keeps the result only if it verifies and is strictly
better; constant-control requests are left to the NLP (one (v, omega) has no room to refine).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray
from planner.model.vehicle import max_wheel_speed_rad_per_step, rollout
from planner.planning.assemble import follow_on_controls, make_plan
from planner.planning.geometry import cut_areas

TERMINAL_MARGIN = 2e-6
"""The refinement keeps the terminal offset and heading this far inside their tolerances [m or
rad], so that the re-simulated plan verifies (``violations`` allows 1e-6 beyond them)."""
ACTIVE_TOL = 1e-5
"""A limit within this distance of its bound, in scaled control space (fractions of the step
and turn limits), is active: the search direction moves along it, not across it. IPOPT's
interior point stops ~1e-7 rad inside bounds it means to touch: that counts as on them."""
AREA_FLOOR_M2 = 1e-6
"""A plan cutting less than this [m^2] outside the roadway is left as it is."""
FD_STEP = 1e-4
"""Forward-difference step in scaled units (fractions of the step and turn limits): 80 um and
0.3 mdeg at the defaults; the exact area is smooth at that scale (shapely is exact to ~1e-12)."""


@dataclass(frozen=True)
class RefineBudget:
    """Counts that bound the refinement (never wall time)."""

    gradients: int = 30
    """Finite-difference gradients of the exact area (each one score per transition control)."""
    trials: int = 4
    """Trial steps per gradient; each failed one shrinks the trust radius."""
    radius: float = 0.25
    """Initial trust radius, the largest change of a control in fractions of its limit."""
    quasi_newton: bool = True
    """Projected BFGS steps (default); False: projected steepest descent, the alternative
    measured in docs/model.md."""


@dataclass(frozen=True)
class RefineResult:
    """The refined transition controls (mine frame) and the effort spent."""

    v: FloatArray
    omega: FloatArray
    derived_area_m2: float
    """Exact derived area of the refined plan, follow-on steps included [m^2]."""
    start_area_m2: float
    """The same of the plan it started from [m^2]."""
    scores: int
    """Exact scores evaluated."""
    iterations: int
    """Gradients taken."""


class ControlProblem:
    """The refinement's (and the warm correction's, planner/planning/warm.py) view of a
    request: exact area, limits as rows ``c(x) <= 0``."""

    def __init__(self, request: PlanRequest, n: int) -> None:
        self.request = request
        self.n = n
        veh, lim, req = request.vehicle, request.limits, request.requirements
        _, self.d0, self.th0 = (
            float(c) for c in request.roadway.pose_to_road(request.start.as_tuple())
        )
        self.scale = np.concatenate(
            [np.full(n, lim.max_step_m), np.full(n, lim.max_turn_rad_per_step)]
        )
        self.lat_tol = req.terminal_lateral_tol_m - TERMINAL_MARGIN
        self.head_tol = req.terminal_heading_tol_rad - TERMINAL_MARGIN
        # linear rows a x <= b (unscaled x = (v, omega))
        eye, zero = np.eye(n), np.zeros((n, n))
        rows: list[FloatArray] = [np.hstack([eye, zero]), np.hstack([-eye, zero])]
        rhs: list[FloatArray] = [np.full(n, lim.max_step_m), np.full(n, -lim.min_step_m)]
        rows += [np.hstack([zero, eye]), np.hstack([zero, -eye])]
        rhs += [np.full(n, lim.max_turn_rad_per_step)] * 2
        if n > 1:
            diff = np.diff(eye, axis=0)  # w_{k+1} - w_k
            z1 = np.zeros((n - 1, n))
            rows += [np.hstack([z1, diff]), np.hstack([z1, -diff])]
            rhs += [np.full(n - 1, lim.max_turn_change_rad_per_step)] * 2
        w_max = max_wheel_speed_rad_per_step(veh, lim.step_duration_s)
        for slip, sign in ((request.slip.left, -1.0), (request.slip.right, 1.0)):
            k = 1.0 / (2.0 * veh.wheel_radius_m * (1.0 - slip))
            wheel = np.hstack([2.0 * k * eye, sign * veh.track_gauge_m * k * eye])
            rows += [wheel, -wheel]
            rhs += [np.full(n, w_max)] * 2
        # heading at the end, th0 + sum(omega), is linear in omega
        head = np.concatenate([np.zeros(n), np.ones(n)])
        rows += [head[None, :], -head[None, :]]
        rhs += [np.array([self.head_tol - self.th0]), np.array([self.head_tol + self.th0])]
        if request.follow_on_steps > 0:  # the first follow-on turn is -th_end
            last = np.zeros(2 * n)
            last[2 * n - 1] = 1.0
            fo = -head - last  # -(th0 + sum omega) - omega_{n-1}
            rows += [fo[None, :], -fo[None, :]]
            tc = lim.max_turn_change_rad_per_step
            rhs += [np.array([tc + self.th0]), np.array([tc - self.th0])]
        self.a_lin = np.vstack(rows)
        self.b_lin = np.concatenate(rhs)
        self.scores = 0

    # --- exact objective -----------------------------------------------------------------------
    def area(self, x: FloatArray) -> float:
        """Exact derived area of the plan with transition controls x, follow-on included."""
        self.scores += 1
        req = self.request
        v, w = x[: self.n], x[self.n :]
        end = rollout(req.start.as_tuple(), v, w)[-1]  # as make_plan does: the same area
        fv, fw = follow_on_controls(req, end)
        derived, _, _ = cut_areas(
            req.start.as_tuple(),
            np.concatenate([v, fv]),
            np.concatenate([w, fw]),
            req.vehicle,
            req.roadway,
        )
        return derived

    # --- the end offset d (nonlinear) and its gradient --------------------------------------------
    def end_offset(self, x: FloatArray) -> tuple[float, FloatArray]:
        """Road-frame lateral offset of P after the transition [m] and its gradient (2n,)."""
        n = self.n
        v, w = x[:n], x[n:]
        half = w / 2.0
        sinc = np.sinc(half / np.pi)
        # d/du sinc(u) = (u cos u - sin u) / u^2, its series -u/3 near 0
        small = np.abs(half) < 1e-4
        safe = np.where(small, 1.0, half)
        dsinc = np.where(small, -half / 3.0, (safe * np.cos(safe) - np.sin(safe)) / safe**2)
        mid = self.th0 + np.concatenate([[0.0], np.cumsum(w)[:-1]]) + half
        chord = v * sinc
        d = self.d0 + float(np.sum(chord * np.sin(mid)))
        lever = chord * np.cos(mid)  # d(d)/d(mid_k)
        # mid_k depends on omega_j with weight 1 for j < k and 1/2 for j = k
        after = np.concatenate([np.cumsum(lever[::-1])[::-1][1:], [0.0]])
        grad_w = after + 0.5 * lever + v * 0.5 * dsinc * np.sin(mid)
        grad_v = sinc * np.sin(mid)
        return d, np.concatenate([grad_v, grad_w])

    def constraints(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Values c(x) (<= 0 is feasible) and their Jacobian, rows in unscaled units."""
        d, grad = self.end_offset(x)
        c = np.concatenate([self.a_lin @ x - self.b_lin, [d - self.lat_tol, -d - self.lat_tol]])
        return c, np.vstack([self.a_lin, grad, -grad])

    def repair(self, x: FloatArray, keep: FloatArray) -> FloatArray:
        """Newton steps on the end offset back into its tolerance, along the null space of
        the rows ``keep`` (the active linear limits, scaled), at most three."""
        for _ in range(3):
            d, grad = self.end_offset(x)
            target = min(max(d, -self.lat_tol), self.lat_tol)
            if d == target:
                break
            g = _project(grad * self.scale, keep)
            gg = float(g @ g)
            if gg <= 0.0:
                break
            x = x + self.scale * g * (target - d) / gg
        return x


def _project(vec: FloatArray, rows: FloatArray) -> FloatArray:
    """``vec`` minus its component in the span of ``rows`` (k, m); rows may be dependent."""
    if rows.size == 0:
        return vec
    coef, *_ = np.linalg.lstsq(rows.T, vec, rcond=None)
    out: FloatArray = vec - rows.T @ coef
    return out


def _direction(g: FloatArray, jac: FloatArray, active: list[int]) -> tuple[FloatArray, list[int]]:
    """Rosen's projected steepest descent in scaled units; releases limits with a negative
    multiplier. Returns the direction and the rows kept active."""
    act = list(active)
    for _ in range(len(active) + 1):
        if not act:
            return -g, act
        rows = jac[act]
        mu, *_ = np.linalg.lstsq(rows @ rows.T, -(rows @ g), rcond=None)
        d = -g - rows.T @ mu
        worst = int(np.argmin(mu))
        if mu[worst] >= -1e-12:
            return d, act
        act.pop(worst)
    return np.zeros_like(g), act


def _bfgs_update(hess: FloatArray | None, s: FloatArray, y: FloatArray) -> FloatArray:
    """Powell-damped BFGS update of the Hessian model (identity scaled by y'y/s'y at first)."""
    sy = float(s @ y)
    if hess is None:
        gamma = float(y @ y) / sy if sy > 1e-12 else 1.0
        hess = np.eye(s.size) * max(gamma, 1e-6)
    bs = hess @ s
    sbs = float(s @ bs)
    if sbs <= 1e-16:
        return hess
    theta = 1.0 if sy >= 0.2 * sbs else 0.8 * sbs / (sbs - sy)
    r = theta * y + (1.0 - theta) * bs
    out: FloatArray = hess - np.outer(bs, bs) / sbs + np.outer(r, r) / float(s @ r)
    return out


def _newton_direction(g: FloatArray, hess: FloatArray, rows: FloatArray) -> FloatArray:
    """The quasi-Newton step in the null space of the active ``rows``: -Z (Z'BZ)^-1 Z'g."""
    if rows.size:
        _, sv, vt = np.linalg.svd(rows)
        rank = int(np.sum(sv > 1e-10 * max(sv[0], 1.0)))
        basis = vt[rank:].T
    else:
        basis = np.eye(g.size)
    if basis.size == 0:
        return np.zeros_like(g)
    reduced = basis.T @ hess @ basis
    step = np.linalg.solve(reduced + 1e-12 * np.eye(reduced.shape[0]), basis.T @ g)
    out: FloatArray = -basis @ step
    return out


def refine(
    request: PlanRequest,
    v: FloatArray,
    omega: FloatArray,
    verify: Callable[[FloatArray, FloatArray], bool],
    budget: RefineBudget | None = None,
    area0: float | None = None,
) -> RefineResult | None:
    """Refine transition controls ``(v, omega)`` (mine frame) on the exact derived area.

    ``verify(v, omega)`` says whether controls meet every limit and requirement (the caller's
    ``planning.violations``); every accepted step verifies. ``area0`` is their exact derived
    area when the caller has it (saves a score). Returns None when nothing strictly better was
    found (or the request leaves nothing to refine).
    """
    budget = budget or RefineBudget()
    n = v.size
    if n == 0 or request.requirements.constant_controls:
        return None
    prob = ControlProblem(request, n)
    scale = prob.scale
    x = np.concatenate([v, omega]).astype(float)
    f = prob.area(x) if area0 is None else area0
    if f <= AREA_FLOOR_M2:
        return None
    f0 = f
    radius = budget.radius
    iterations = 0
    hess: FloatArray | None = None  # BFGS model of the Hessian, scaled units
    last: tuple[FloatArray, FloatArray] | None = None  # (z, gradient) of the previous iterate
    for _ in range(budget.gradients):
        iterations += 1
        z = x / scale
        if last is None or not np.array_equal(z, last[0]):
            g = np.empty(2 * n)
            for i in range(2 * n):  # forward differences in scaled units
                zi = z.copy()
                zi[i] += FD_STEP
                g[i] = (prob.area(zi * scale) - f) / FD_STEP
            if budget.quasi_newton and last is not None:
                hess = _bfgs_update(hess, z - last[0], g - last[1])
            last = (z, g)
        else:  # the last quasi-Newton step failed here: retry along the projected gradient
            hess = None
            radius = budget.radius
        c, jac = prob.constraints(x)
        jac_s = jac * scale[None, :]
        norms = np.linalg.norm(jac_s, axis=1)
        active = [i for i in range(c.size) if c[i] > -ACTIVE_TOL * norms[i]]
        d, kept = _direction(g, jac_s, active)
        if hess is not None:
            d = _newton_direction(g, hess, jac_s[kept])
        keep_lin = jac_s[[i for i in kept if i < prob.a_lin.shape[0]]]
        size = float(np.max(np.abs(d)))
        if size <= 1e-12:
            break
        # longest step the (linearised) limits allow along d
        rate = jac_s @ d
        room = np.where(rate > 1e-15, -c / np.where(rate > 1e-15, rate, 1.0), np.inf)
        room[active] = np.inf
        alpha_max = float(np.min(room)) if room.size else math.inf
        improved = False
        for _ in range(budget.trials):
            alpha = min(alpha_max, radius / size)
            xt = prob.repair(x + alpha * d * scale, keep_lin)
            if verify(xt[:n], xt[n:]):
                ft = prob.area(xt)
                if ft < f:
                    x, f, improved = xt, ft, True
                    if alpha >= radius / size:
                        radius *= 2.0
                    break
            radius /= 4.0
            if alpha_max < radius / size:
                alpha_max /= 4.0  # the limit itself cut the step: shorten it too
        if not improved and hess is None:
            break
    if f >= f0:
        return None
    return RefineResult(x[:n].copy(), x[n:].copy(), f, f0, prob.scores, iterations)


@dataclass(frozen=True)
class RefineRecord:
    """What the refinement did for one plan (for ``SolverInfo``)."""

    scores: int
    time_ms: float  # report only: nothing reads it to decide
    improved: bool


def refined_plan(
    request: PlanRequest, plan: Plan, verify: Callable[[FloatArray, FloatArray], bool]
) -> tuple[Plan, RefineRecord]:
    """``plan`` refined on the exact derived area when ``request.quality == "best"``.

    The refined plan replaces it only if it verifies (``verify``, the full re-simulated check)
    and its exact derived area, re-scored by ``make_plan``, is strictly smaller.
    """
    if request.quality != "best":
        return plan, RefineRecord(0, 0.0, False)
    t0 = time.perf_counter()  # for the report only
    k = plan.metrics.transition_steps
    res = refine(request, plan.v[:k], plan.omega[:k], verify, area0=plan.metrics.derived_area_m2)
    better = plan
    if res is not None and verify(res.v, res.omega):
        candidate = make_plan(request, res.v, res.omega, plan.planner, plan.solver)
        if candidate.metrics.derived_area_m2 < plan.metrics.derived_area_m2:
            better = candidate
    scores = res.scores if res is not None else 0
    return better, RefineRecord(scores, (time.perf_counter() - t0) * 1e3, better is not plan)
