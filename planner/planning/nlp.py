"""The path-correction NLP (CasADi + IPOPT), built once per step count and reused.

The problem is posed in the roadway frame (s along the line, d lateral, heading relative to the
line), shifted so the start has s = 0 and mirrored so the start head is on the d >= 0 side; the
caller (planner/planning/search.py) maps requests into this frame. That makes the NLP independent of
where the roadway lies: only the start offset, the vehicle, the slip and the corridor are NLP
parameters, and every limit or requirement is a bound passed per request. Multiple shooting: the
poses after every step are decision variables next to the per-step controls (v, omega).

Two variants share one construction:

- ``main``: minimise a smooth surrogate of the derived excavation area (docs/model.md,
  "The surrogate") plus a small smoothness term, subject to every limit and requirement;
- ``elastic``: the same dynamics and control limits, but the terminal tolerances, the
  head-crossing requirement and the final along-line bounds get non-negative slacks whose
  normalised sum is minimised; a zero optimum proves feasibility, a positive one measures the
  smallest relaxation. It never reports infeasibility itself, so it answers quickly.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from planner.model.units import FloatArray

Variant = Literal["main", "elastic"]

NLP_SUBSTEPS = 3
"""Sub-poses per step at which the surrogate and the head-crossing constraint are evaluated."""
SOFTPLUS_SHARPNESS = 20.0  # [1/m] softplus(beta*x)/beta ~ max(x, 0) with 5 cm rounding
START_EDGE_SOFTNESS_M = 0.05  # [m] width of the smooth start-footprint indicator
SMOOTHNESS_WEIGHT = 0.2  # [m^2] weight of the normalised turn-change and step-change penalty
PROGRESS_WEIGHT = 0.05  # [m^2] reward of the mean step (per 0.8 m): long steps when area ties
HEAD_MARGIN_M = 1e-3  # [m] head clearance kept from the line when it may not cross
TOL_MARGIN = 1e-6  # [m or rad] tolerances are tightened by this so re-simulation verifies them
MAX_ITERATIONS = 300
"""IPOPT iteration cap of one solve: the only bound on a solve, so the same request gives the
same answer at any load (a wall-time cap would not; deadlines belong to the caller's edge)."""
SLACK_SCALE = {"lateral": 0.01, "heading": math.radians(0.2), "head": 0.01, "along": 0.1}
"""Normalisation of the elastic slacks [m, rad, m, m]: relaxing each by one unit costs the same."""

#: order of the NLP parameter vector
PARAM_NAMES = (
    "d0",  # [m] start lateral offset (mirrored so the start head has d >= 0)
    "th0",  # [rad] start heading relative to the line
    "front",  # [m] a, reference point to front
    "rear",  # [m] L - a, reference point to rear
    "half_width",  # [m] W / 2 of the body
    "gauge",  # [m] track gauge B
    "radius",  # [m] drive-wheel radius r
    "slip_left",  # [-] nominal slip of the (mirrored) left track
    "slip_right",  # [-] nominal slip of the (mirrored) right track
    "corridor_half_width",  # [m]
    "weight_lateral",  # [1] elastic: weight of the terminal lateral slack
    "weight_heading",  # [1] elastic: weight of the terminal heading slack
    "weight_head",  # [1] elastic: weight of the head-crossing slack
    "weight_along",  # [1] elastic: weight of the final along-line slack
)
SLACK_NAMES = ("lateral", "heading", "head", "along")


def ca_sinc(u: ca.SX) -> ca.SX:
    """sin(u)/u with its Taylor series near 0; the safe divisor keeps both branches finite."""
    small = ca.fabs(u) < 1e-3
    u_safe = ca.if_else(small, 1.0, u)
    return ca.if_else(small, 1.0 - u**2 / 6.0 + u**4 / 120.0, ca.sin(u_safe) / u_safe)


def ca_arc(s: ca.SX, d: ca.SX, th: ca.SX, v: ca.SX, om: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Exact arc update in the sinc form (docs/model.md, "The arc step")."""
    chord = v * ca_sinc(om / 2.0)
    mid = th + om / 2.0
    return s + chord * ca.cos(mid), d + chord * ca.sin(mid), th + om


def _softplus(x: ca.SX) -> ca.SX:
    beta = SOFTPLUS_SHARPNESS
    # log(1 + exp(beta x)) / beta, written to stay finite for large |x|
    return (ca.fmax(beta * x, 0.0) + ca.log1p(ca.exp(-ca.fabs(beta * x)))) / beta


def _sigmoid(x: ca.SX) -> ca.SX:
    return 0.5 * (1.0 + ca.tanh(x / (2.0 * START_EDGE_SOFTNESS_M)))


@dataclass(frozen=True)
class NLPBounds:
    """Per-request bounds of the NLP, in the NLP's (shifted, mirrored) roadway frame."""

    v_min: float  # [m/step]
    v_max: float  # [m/step]
    turn_max: float  # [rad/step]
    turn_change_max: float  # [rad/step per step]
    wheel_max: float  # [rad/step]
    lateral_tol: float  # [m]
    heading_tol: float  # [rad]
    head_may_cross: bool
    follow_on: bool
    """Whether follow-on steps come after the transition (bounds the last turn change)."""
    along_min: float  # [m] relative to the start's s; -inf when unbounded
    along_max: float  # [m] relative to the start's s; +inf when unbounded
    constant_controls: bool


@dataclass(frozen=True)
class NLPResult:
    """One IPOPT solve: controls and poses (NLP frame), status and effort."""

    status: str
    success: bool
    v: FloatArray  # (n,) [m/step]
    omega: FloatArray  # (n,) [rad/step]
    poses: FloatArray  # (n, 3) (s, d, heading) after each step
    objective: float
    slacks: dict[str, float]  # elastic variant only: the relaxation of each requirement
    iterations: int
    solve_time_ms: float


class CorrectionNLP:
    """The NLP for exactly ``steps`` transition steps, compiled once.

    Parameters
    ----------
    steps : int
        Number of transition steps n.
    variant : {"main", "elastic"}
        See the module docstring.
    """

    def __init__(self, steps: int, variant: Variant = "main") -> None:
        t0 = time.perf_counter()
        self.steps = n = steps
        self.variant = variant
        m = NLP_SUBSTEPS

        # --- parameters ---------------------------------------------------------------------
        p = ca.SX.sym("p", len(PARAM_NAMES))
        d0, th0, front, rear, half_w, gauge, radius, slip_l, slip_r, hw = ca.vertsplit(p[:10])
        slack_weights = ca.vertsplit(p[10:14])

        # --- decision variables -------------------------------------------------------------
        v = ca.SX.sym("v", n)  # [m/step]
        om = ca.SX.sym("om", n)  # [rad/step]
        S = ca.SX.sym("S", n)  # [m] along-line coordinate of P after each step
        D = ca.SX.sym("D", n)  # [m] lateral offset of P after each step
        TH = ca.SX.sym("TH", n)  # [rad] heading after each step
        parts = [v, om, S, D, TH]
        slack = ca.SX.sym("slack", 4) if variant == "elastic" else ca.SX.sym("slack", 0)
        if variant == "elastic":
            parts.append(slack)
        x = ca.vertcat(*parts)
        self._n_x = x.numel()

        g: list[ca.SX] = []
        self._rows: dict[str, tuple[int, int]] = {}

        def add(name: str, rows: list[ca.SX]) -> None:
            start = sum(int(r.numel()) for r in g)
            g.extend(rows)
            self._rows[name] = (start, start + sum(int(r.numel()) for r in rows))

        # --- dynamics (multiple shooting) ---------------------------------------------------
        prev = (ca.SX(0.0), d0, th0)
        dyn = []
        area = ca.SX(0.0)
        head_d = []
        # start-footprint frame: excavated already, so points inside it cost nothing
        c0, s0 = ca.cos(th0), ca.sin(th0)
        for k in range(n):
            s_k, d_k, th_k = prev
            nxt = ca_arc(s_k, d_k, th_k, v[k], om[k])
            dyn += [S[k] - nxt[0], D[k] - nxt[1], TH[k] - nxt[2]]
            for j in range(1, m + 1):
                _, fd, fth = ca_arc(s_k, d_k, th_k, v[k] * j / m, om[k] * j / m)
                cth, sth = ca.cos(fth), ca.sin(fth)
                head_d.append(fd + front * sth)
                # Front corners lead the cut: all the ground they pass is new (docs/model.md).
                for side in (1, -1):
                    cd = fd + front * sth + side * half_w * cth
                    area += (v[k] / m) * (_softplus(cd - hw) + _softplus(-cd - hw))
            # Rear corners cut new ground only where they swing out of the start footprint and
            # of the front corners' track: sampled at step ends, outside the start footprint.
            for side in (1, -1):
                cs = S[k] - rear * ca.cos(TH[k]) - side * half_w * ca.sin(TH[k])
                cd = D[k] - rear * ca.sin(TH[k]) + side * half_w * ca.cos(TH[k])
                u = c0 * cs + s0 * (cd - d0)  # corner in the start body frame
                w = -s0 * cs + c0 * (cd - d0)
                inside0 = (
                    _sigmoid(front - u)
                    * _sigmoid(u + rear)
                    * _sigmoid(half_w - w)
                    * _sigmoid(half_w + w)
                )
                area += v[k] * (_softplus(cd - hw) + _softplus(-cd - hw)) * (1.0 - inside0)
            prev = (S[k], D[k], TH[k])
        add("dynamics", [ca.vertcat(*dyn)])

        # --- wheel speeds through the inverse kinematics with the nominal slip --------------
        wheel_l = (2.0 * v - om * gauge) / (2.0 * radius * (1.0 - slip_l))
        wheel_r = (2.0 * v + om * gauge) / (2.0 * radius * (1.0 - slip_r))
        add("wheels", [wheel_l, wheel_r])

        # --- smoothness and constant controls ----------------------------------------------
        # the first follow-on step turns by -TH_n (removing the residual heading), so the change
        # from the last transition turn is om_n + TH_n
        add("follow_on_turn", [om[-1] + TH[-1]])
        if n > 1:
            add("turn_change", [om[1:] - om[:-1]])
            add("constant", [v[1:] - v[0], om[1:] - om[0]])

        # --- operational requirements -------------------------------------------------------
        head = ca.vertcat(*head_d)
        if variant == "elastic":
            s_lat, s_th, s_head, s_along = ca.vertsplit(slack)
            add("head", [head + s_head])
            add("terminal_lateral", [D[-1] - s_lat, D[-1] + s_lat])
            add("terminal_heading", [TH[-1] - s_th, TH[-1] + s_th])
            add("along", [S[-1] + s_along, S[-1] - s_along])
        else:
            add("head", [head])
            add("along", [S[-1]])

        # --- objective ----------------------------------------------------------------------
        om_prev = ca.vertcat(om[0], om[:-1])
        v_prev = ca.vertcat(v[0], v[:-1])
        smooth = (
            SMOOTHNESS_WEIGHT
            * (ca.sumsqr((om - om_prev) / math.radians(3.0)) + ca.sumsqr((v - v_prev) / 0.8))
            / max(n, 1)
        )
        progress = -PROGRESS_WEIGHT * ca.sum1(v) / (0.8 * max(n, 1))
        if variant == "elastic":
            scales = [
                SLACK_SCALE["lateral"],
                SLACK_SCALE["heading"],
                SLACK_SCALE["head"],
                SLACK_SCALE["along"],
            ]
            relax = sum(slack_weights[i] * slack[i] / scales[i] for i in range(4))
            f = relax + 1e-4 * (area + smooth + progress)
        else:
            f = area + smooth + progress

        g_all = ca.vertcat(*g)
        self._n_g = g_all.numel()
        opts: dict[str, Any] = {
            "print_time": 0,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": MAX_ITERATIONS,
            "ipopt.tol": 1e-6,  # optimality; feasibility is held much tighter:
            "ipopt.constr_viol_tol": 1e-8,  # plans are re-simulated and verified to 1e-7
            "ipopt.acceptable_iter": 0,  # never accept a merely "acceptable" point as a plan
            "ipopt.mu_strategy": "adaptive",
        }
        self._solver = ca.nlpsol(
            f"correction_{variant}_{n}", "ipopt", {"x": x, "p": p, "f": f, "g": g_all}, opts
        )
        self._lock = threading.Lock()
        self.build_time_s = time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------
    def _bounds(self, b: NLPBounds) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        n, inf = self.steps, np.inf
        lbx = np.concatenate(
            [
                np.full(n, b.v_min),  # v_min <= v <= v_max
                np.full(n, -b.turn_max),  # -turn_max <= omega <= turn_max
                np.full(n, -inf),
                np.full(n, -inf),
                np.full(n, -inf),
            ]
        )
        ubx = np.concatenate([np.full(n, b.v_max), np.full(n, b.turn_max), np.full(3 * n, inf)])
        if self.variant == "elastic":
            lbx = np.concatenate([lbx, np.zeros(4)])  # 0 <= slack
            ubx = np.concatenate([ubx, np.full(4, inf)])
        else:  # terminal tolerances: -tol <= D_n <= tol, -tol <= TH_n <= tol
            lbx[3 * n - 1], ubx[3 * n - 1] = -inf, inf
            lat, head = b.lateral_tol - TOL_MARGIN, b.heading_tol - TOL_MARGIN
            lbx[4 * n - 1], ubx[4 * n - 1] = -lat, lat
            lbx[5 * n - 1], ubx[5 * n - 1] = -head, head
        lbg = np.zeros(self._n_g)
        ubg = np.zeros(self._n_g)

        def put(name: str, lo: float | FloatArray, hi: float | FloatArray) -> None:
            if name in self._rows:
                a, z = self._rows[name]
                lbg[a:z], ubg[a:z] = lo, hi

        put("dynamics", 0.0, 0.0)
        put("wheels", -b.wheel_max, b.wheel_max)
        put("turn_change", -b.turn_change_max, b.turn_change_max)
        change = b.turn_change_max if b.follow_on else inf
        put("follow_on_turn", -change, change)
        put("constant", 0.0 if b.constant_controls else -inf, 0.0 if b.constant_controls else inf)
        put("head", -inf if b.head_may_cross else HEAD_MARGIN_M, inf)
        if self.variant == "elastic":
            put(
                "terminal_lateral", np.array([-inf, -b.lateral_tol]), np.array([b.lateral_tol, inf])
            )
            put(
                "terminal_heading", np.array([-inf, -b.heading_tol]), np.array([b.heading_tol, inf])
            )
            put("along", np.array([b.along_min, -inf]), np.array([inf, b.along_max]))
        else:
            put("along", b.along_min + TOL_MARGIN, b.along_max - TOL_MARGIN)
        return lbx, ubx, lbg, ubg

    def solve(
        self,
        params: FloatArray,
        bounds: NLPBounds,
        guess_v: FloatArray,
        guess_omega: FloatArray,
    ) -> NLPResult:
        """Solve for one request.

        Parameters
        ----------
        params : array, shape (len(PARAM_NAMES),)
            NLP parameters in the order of ``PARAM_NAMES``.
        bounds : NLPBounds
        guess_v, guess_omega : arrays, shape (n,)
            Initial guess of the controls; the poses are initialised by rolling them out.
        """
        n = self.steps
        gs = np.zeros(n)
        gd = np.zeros(n)
        gth = np.zeros(n)
        s, d, th = 0.0, float(params[0]), float(params[1])
        for k in range(n):  # roll the guess out with the same arc step as the NLP
            chord = guess_v[k] * float(np.sinc(guess_omega[k] / 2.0 / np.pi))
            mid = th + guess_omega[k] / 2.0
            s, d, th = s + chord * math.cos(mid), d + chord * math.sin(mid), th + guess_omega[k]
            gs[k], gd[k], gth[k] = s, d, th
        x0 = np.concatenate([guess_v, guess_omega, gs, gd, gth])
        lbx, ubx, lbg, ubg = self._bounds(bounds)
        if self.variant == "elastic":
            x0 = np.concatenate([x0, np.zeros(4)])
        x0 = np.clip(x0, lbx, ubx)
        t0 = time.perf_counter()
        with self._lock:  # a compiled casadi Function keeps per-call work memory
            sol = self._solver(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            stats = self._solver.stats()
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        xs = np.asarray(sol["x"]).ravel()
        status = str(stats.get("return_status", "unknown"))
        slacks: dict[str, float] = {}
        if self.variant == "elastic":
            slacks = {k: float(val) for k, val in zip(SLACK_NAMES, xs[5 * n :], strict=True)}
        return NLPResult(
            status=status,
            success=bool(stats.get("success", False)),
            v=xs[:n].copy(),
            omega=xs[n : 2 * n].copy(),
            poses=np.stack([xs[2 * n : 3 * n], xs[3 * n : 4 * n], xs[4 * n : 5 * n]], axis=1),
            objective=float(sol["f"]),
            slacks=slacks,
            iterations=int(stats.get("iter_count", 0)),
            solve_time_ms=elapsed_ms,
        )


_cache: dict[tuple[int, Variant], CorrectionNLP] = {}
_cache_lock = threading.Lock()


def get_nlp(steps: int, variant: Variant = "main") -> CorrectionNLP:
    """The compiled NLP for ``steps`` steps, built at first use and cached for the process."""
    key = (steps, variant)
    with _cache_lock:
        nlp = _cache.get(key)
        if nlp is None:
            nlp = _cache[key] = CorrectionNLP(steps, variant)
        return nlp


def cached_solvers() -> list[tuple[int, str]]:
    """The (steps, variant) pairs built so far in this process."""
    with _cache_lock:
        return sorted(_cache)
