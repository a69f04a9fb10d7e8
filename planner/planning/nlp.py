"""The path-correction NLP (CasADi + IPOPT), built once per step count and reused.

The problem is posed in the roadway frame (s along the line, d lateral, heading relative to the
line), shifted so the start has s = 0 and mirrored so the start head is on the d >= 0 side; the
caller (planner/planning/candidates.py) maps requests into this frame. That makes the NLP
independent of where the roadway lies: only the start offset, the vehicle, the slip and the
corridor are NLP parameters (``NLPParams``), and every limit or requirement is a bound passed per
request (``NLPBounds``). Multiple shooting: the poses after every step are decision variables
next to the per-step controls (v, omega). Where each variable, parameter and constraint row lies
is named once, in the solver's ``layout`` (planner/planning/nlp_layout.py).

Two variants share one construction, each for a straight roadway or one with bends:

- ``main``: minimise a smooth surrogate of the derived excavation area (docs/model.md,
  "The surrogate") plus a small smoothness term, subject to every limit and requirement;
- ``elastic``: the same dynamics and control limits, but the terminal tolerances, the
  head-crossing requirement and the final along-line bounds get non-negative slacks whose
  normalised sum is minimised; a zero optimum proves feasibility, a positive one measures the
  smallest relaxation. It never reports infeasibility itself, so it answers quickly.

Variants for a roadway with bends (``-bend``: offsets, chainage and tangent from the centre
line's pieces, planner/planning/bend_frame.py) and for keep-out zones near the plan (``-zones``:
each zone a lateral limit over a chainage interval, planner/planning/zones.py) keep one compiled
solver per step count: the centre line and the zones are parameters (docs/model.md).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Literal, cast

import casadi as ca
import numpy as np

from planner.model.errors import SolversNotBuilt
from planner.model.units import FloatArray
from planner.planning.bend_frame import PIECE_PARAMS, PIECES, CaCentreLine
from planner.planning.geometry import DEFAULT_SAMPLES_PER_STEP
from planner.planning.nlp_layout import (
    PARAM_NAMES,
    BlockStack,
    NLPBounds,
    NLPBox,
    NLPLayout,
    NLPParams,
    NLPResult,
    request_box,
)
from planner.planning.nlp_terms import ca_arc, corner_tracks, shooting_poses, sigmoid, softplus
from planner.planning.zones import (
    ROW_EPS_M,
    ZONE_BLOCK,
    ZONE_SLACK_NAMES,
    ZONE_SLACK_SCALE_M,
    CaZones,
    RoadFrame,
)

Variant = Literal[
    "main",
    "elastic",
    "main-bend",
    "elastic-bend",
    "main-zones",
    "elastic-zones",
    "main-bend-zones",
    "elastic-bend-zones",
]
BEND_PARAMS = PIECES * len(PIECE_PARAMS) + 1
"""Extra parameters of a ``-bend`` solver: the pieces (``bend_frame.pieces_in_window``
flattened), then the first follow-on step's length [m] (its turn follows the curvature)."""

NLP_SUBSTEPS = 3
"""Sub-poses per step at which the surrogate and the head-crossing constraint are evaluated."""
SMOOTHNESS_WEIGHT = 0.2  # [m^2] weight of the normalised turn-change and step-change penalty
PROGRESS_WEIGHT = 0.05  # [m^2] reward of the mean step / STEP_SCALE_M: long steps on area ties
TURN_SCALE_RAD = math.radians(3.0)  # [rad/step] turn-change normaliser (the default turn limit)
STEP_SCALE_M = 0.8  # [m/step] step normaliser of smoothness and progress (the default max step)
ELASTIC_SURROGATE_WEIGHT = 1e-4  # [1/m^2] the main objective's share of the elastic one
MAX_ITERATIONS = 300
"""IPOPT iteration cap of one solve: the only bound on a solve, so the same request gives the
same answer at any load (a wall-time cap would not; deadlines belong to the caller's edge)."""
PROBE_ITERATIONS = 40
"""IPOPT iteration cap of a main ``-bend`` solver's probe (``solve(probe=True)``): a solve from
a guess that has not proved feasibility, given up early (docs/model.md, "Candidates")."""
SLACK_SCALE = {"lateral": 0.01, "heading": math.radians(0.2), "head": 0.01, "along": 0.1}
"""Normalisation of the elastic slacks [m, rad, m, m]: relaxing each by one unit costs the same."""
SLACK_NAMES = tuple(SLACK_SCALE)
"""The elastic slacks, in their order in the decision vector."""


class CorrectionNLP:
    """The NLP for exactly ``steps`` transition steps, compiled once.

    Parameters
    ----------
    steps : int
        Number of transition steps n.
    variant : {"main", "elastic"} with "-bend" and/or "-zones"
        See the module docstring.
    """

    def __init__(self, steps: int, variant: Variant = "main") -> None:
        t0 = time.perf_counter()
        self.steps = n = steps
        self.variant = variant
        elastic = variant.startswith("elastic")
        bend = "-bend" in variant
        zoned = variant.endswith("-zones")
        m = NLP_SUBSTEPS

        # --- parameters ---------------------------------------------------------------------
        n_p = len(PARAM_NAMES)
        n_bend = BEND_PARAMS if bend else 0
        p = ca.SX.sym("p", n_p + n_bend + (ZONE_BLOCK if zoned else 0))
        par = dict(zip(PARAM_NAMES, ca.vertsplit(p)[:n_p], strict=True))
        pieces = p[n_p : n_p + BEND_PARAMS - 1] if bend else ca.SX(0, 1)
        follow_on_step = p[n_p + BEND_PARAMS - 1] if bend else ca.SX(0.0)  # [m]
        zones = CaZones(p[n_p + n_bend :], bend, m) if zoned else None
        d0, th0, front, rear = par["d0"], par["th0"], par["front"], par["rear"]
        half_w, hw = par["half_width"], par["corridor_half_width"]

        # --- decision variables -------------------------------------------------------------
        x = BlockStack()
        v = x.push("v", ca.SX.sym("v", n))  # [m/step]
        om = x.push("omega", ca.SX.sym("om", n))  # [rad/step]
        S = x.push("s", ca.SX.sym("S", n))  # [m] along-line coordinate of P after each step
        D = x.push("d", ca.SX.sym("D", n))  # [m] lateral offset of P after each step
        TH = x.push("th", ca.SX.sym("TH", n))  # [rad] heading after each step
        self.slack_names = (SLACK_NAMES + (ZONE_SLACK_NAMES if zoned else ())) if elastic else ()
        n_slack = len(self.slack_names)
        slack_x = x.push("slack", ca.SX.sym("slack", n_slack))  # [m, rad, m, m (, m...)] elastic
        slack = dict(zip(self.slack_names, ca.vertsplit(slack_x), strict=True))

        g = BlockStack()

        centre = CaCentreLine(pieces) if bend else None

        def lateral(fs: ca.SX, fd: ca.SX) -> ca.SX:
            """The corridor's lateral offset of a point of the NLP frame."""
            return centre.frame(fs, fd)[1] if centre is not None else fd

        # --- dynamics (multiple shooting) ---------------------------------------------------
        prev = (ca.SX(0.0), d0, th0)
        dyn = []
        area = ca.SX(0.0)
        head_d = []
        zone_rows: list[list[ca.SX]] = [[] for _ in (zones.slots if zones else ())]
        road_frame = RoadFrame(centre)
        # start-footprint frame: excavated already, so points inside it cost nothing
        c0, s0 = ca.cos(th0), ca.sin(th0)
        for k in range(n):
            s_k, d_k, th_k = prev
            step_poses: list[tuple[ca.SX, ca.SX, ca.SX]] = []
            nxt = ca_arc(s_k, d_k, th_k, v[k], om[k])
            dyn += [S[k] - nxt[0], D[k] - nxt[1], TH[k] - nxt[2]]
            for j in range(1, m + 1):
                fs, fd, fth = ca_arc(s_k, d_k, th_k, v[k] * j / m, om[k] * j / m)
                cth, sth = ca.cos(fth), ca.sin(fth)
                head_d.append(lateral(fs + front * cth, fd + front * sth))
                step_poses.append((fs, fd, fth))
                # Front corners lead the cut: all the ground they pass is new (docs/model.md).
                for side in (1, -1):
                    cd = lateral(
                        fs + front * cth - side * half_w * sth,
                        fd + front * sth + side * half_w * cth,
                    )
                    area += (v[k] / m) * (softplus(cd - hw) + softplus(-cd - hw))
            # Rear corners cut new ground only where they swing out of the start footprint and
            # of the front corners' track: sampled at step ends, outside the start footprint.
            for side in (1, -1):
                cs = S[k] - rear * ca.cos(TH[k]) - side * half_w * ca.sin(TH[k])
                cd = D[k] - rear * ca.sin(TH[k]) + side * half_w * ca.cos(TH[k])
                u = c0 * cs + s0 * (cd - d0)  # corner in the start body frame
                w = -s0 * cs + c0 * (cd - d0)
                cd = lateral(cs, cd)
                inside0 = (
                    sigmoid(front - u)
                    * sigmoid(u + rear)
                    * sigmoid(half_w - w)
                    * sigmoid(half_w + w)
                )
                area += v[k] * (softplus(cd - hw) + softplus(-cd - hw)) * (1.0 - inside0)
            if zones is not None:  # the body's edge facing each zone stays out of its strip
                rows = zones.step_rows(step_poses, (front, rear, half_w), road_frame)
                for slot_rows, row in zip(zone_rows, rows, strict=True):
                    slot_rows.append(row)
            prev = (S[k], D[k], TH[k])
        g.push("dynamics", ca.vertcat(*dyn))

        # --- wheel speeds through the inverse kinematics with the nominal slip --------------
        gauge, radius = par["gauge"], par["radius"]
        wheel_l = (2.0 * v - om * gauge) / (2.0 * radius * (1.0 - par["slip_left"]))
        wheel_r = (2.0 * v + om * gauge) / (2.0 * radius * (1.0 - par["slip_right"]))
        g.push("wheels", ca.vertcat(wheel_l, wheel_r))

        # --- where the transition ends, against the centre line ----------------------------
        if centre is not None:
            along_n, lateral_n, tangent_n, _ = centre.frame(S[-1], D[-1])
            heading_n = TH[-1] - tangent_n
        else:
            along_n, lateral_n, heading_n = S[-1], D[-1], TH[-1]

        # --- smoothness and constant controls ----------------------------------------------
        # the first follow-on step turns by -TH_n (removing the residual heading), plus on a bend
        # the tangent's turn over that step, so the change from the last transition turn is
        # om_n + TH_n (- the tangent's change over its length)
        if centre is not None:
            line_turn = centre.tangent_at(along_n + follow_on_step) - tangent_n
            g.push("follow_on_turn", om[-1] + heading_n - line_turn)
        else:
            g.push("follow_on_turn", om[-1] + TH[-1])
        none = ca.SX(0, 1)  # one step has no change between steps
        g.push("turn_change", om[1:] - om[:-1] if n > 1 else none)
        g.push("constant", ca.vertcat(v[1:] - v[0], om[1:] - om[0]) if n > 1 else none)

        # --- operational requirements -------------------------------------------------------
        head = ca.vertcat(*head_d)
        if elastic:
            lat, hdg = slack["lateral"], slack["heading"]
            g.push("head", head + slack["head"])
            g.push("terminal_lateral", ca.vertcat(lateral_n - lat, lateral_n + lat))
            g.push("terminal_heading", ca.vertcat(heading_n - hdg, heading_n + hdg))
            g.push("along", ca.vertcat(along_n + slack["along"], along_n - slack["along"]))
        elif bend:  # the terminal offsets are the centre line's, rows of g
            g.push("head", head)
            g.push("terminal_lateral", lateral_n)
            g.push("terminal_heading", heading_n)
            g.push("along", along_n)
        else:  # the terminal tolerances are bounds on the last pose (NLPLayout x: d, th)
            g.push("head", head)
            g.push("along", S[-1])
        if zones is not None:  # rows <= ROW_EPS_M (the follow-on's <= 0), less the slot's slack
            follow = zones.follow_on_rows(along_n, front, rear)
            if elastic:
                relaxed = [slack[name] for name in ZONE_SLACK_NAMES]
                pairs = zip(zone_rows, relaxed, strict=True)
                zone_rows = [[r - z for r in rows] for rows, z in pairs]
                follow = [r - z for r, z in zip(follow, relaxed, strict=True)]
            g.push("keep_out", ca.vertcat(*(r for rows in zone_rows for r in rows)))
            g.push("keep_out_follow_on", ca.vertcat(*follow))

        # --- objective ----------------------------------------------------------------------
        om_prev = ca.vertcat(om[0], om[:-1])
        v_prev = ca.vertcat(v[0], v[:-1])
        smooth = (
            SMOOTHNESS_WEIGHT
            * (ca.sumsqr((om - om_prev) / TURN_SCALE_RAD) + ca.sumsqr((v - v_prev) / STEP_SCALE_M))
            / max(n, 1)
        )
        progress = -PROGRESS_WEIGHT * ca.sum1(v) / (STEP_SCALE_M * max(n, 1))
        if elastic:
            relax: Any = sum(
                par[f"weight_{name}"] * slack[name] / SLACK_SCALE[name] for name in SLACK_NAMES
            )
            if zones is not None:
                relax += sum(
                    w * slack[name] / ZONE_SLACK_SCALE_M
                    for w, name in zip(zones.weights(), ZONE_SLACK_NAMES, strict=True)
                )
            f = relax + ELASTIC_SURROGATE_WEIGHT * (area + smooth + progress)
        else:
            f = area + smooth + progress

        self.zoned = zoned
        self.zone_fold_shift = zones.fold_shift if zones is not None else 0.0
        self.layout = NLPLayout(n, x.blocks(), g.blocks())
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
        problem = {"x": x.column(), "p": p, "f": f, "g": g.column()}
        self.bend = bend
        name = f"correction_{variant.replace('-', '_')}_{n}"
        self._solver = ca.nlpsol(name, "ipopt", problem, opts)
        # the same problem with a short iteration cap: the search's probe on a bend
        probe = opts | {"ipopt.max_iter": PROBE_ITERATIONS}
        self._probe = (
            ca.nlpsol(f"{name}_probe", "ipopt", problem, probe) if bend and not elastic else None
        )
        self._lock = threading.Lock()
        tracks = corner_tracks(n, DEFAULT_SAMPLES_PER_STEP) if variant == "main" else None
        self.corner_tracks = tracks  # warm.cleared's, built with the main NLP of n steps
        self.build_time_s = time.perf_counter() - t0

    @property
    def oracle(self) -> ca.Function:
        """The compiled ``(x, p) -> (f, g)`` of this NLP (for peers that check against it)."""
        return self._solver.oracle()

    def box(self, b: NLPBounds) -> NLPBox:
        """The numeric bounds of a request: every limit and requirement of ``b``."""
        zone_row_max = ROW_EPS_M + self.zone_fold_shift if self.zoned else None
        elastic = self.variant.startswith("elastic")
        return request_box(self.layout, b, elastic=elastic, bend=self.bend, zone_row=zone_row_max)

    def shooting_point(self, params: NLPParams, v: FloatArray, omega: FloatArray) -> FloatArray:
        """The decision vector x of the controls ``(v, omega)``: the poses rolled out from the
        start with the NLP's arc step, no slack."""
        xs = self.layout.x
        x = np.zeros(xs.size)
        x[xs["v"]], x[xs["omega"]] = v, omega
        x[xs["s"]], x[xs["d"]], x[xs["th"]] = shooting_poses(params, v, omega)
        return x

    def solve(
        self,
        params: NLPParams,
        bounds: NLPBounds,
        guess_v: FloatArray,
        guess_omega: FloatArray,
        *,
        probe: bool = False,
    ) -> NLPResult:
        """Solve for one request.

        Parameters
        ----------
        params : NLPParams
        bounds : NLPBounds
        guess_v, guess_omega : arrays, shape (n,)
            Initial guess of the controls; the poses are initialised by rolling them out.
        probe : bool
            Stop after ``PROBE_ITERATIONS``, not ``MAX_ITERATIONS`` (``-bend`` solvers only).
        """
        solver = self._probe if probe else self._solver
        if solver is None:
            raise ValueError(f"the {self.variant} solver has no probe (-bend solvers do)")
        xs = self.layout.x
        box = self.box(bounds)
        x0 = np.clip(self.shooting_point(params, guess_v, guess_omega), box.lbx, box.ubx)
        p = params.vector(bend=self.bend, zones=self.zoned)
        t0 = time.perf_counter()
        with self._lock:  # a compiled casadi Function keeps per-call work memory
            sol = solver(x0=x0, p=p, lbx=box.lbx, ubx=box.ubx, lbg=box.lbg, ubg=box.ubg)
            stats = solver.stats()
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        x = np.asarray(sol["x"]).ravel()
        slacks = {k: float(val) for k, val in zip(self.slack_names, x[xs["slack"]], strict=True)}
        return NLPResult(
            status=str(stats.get("return_status", "unknown")),
            success=bool(stats.get("success", False)),
            v=x[xs["v"]].copy(),
            omega=x[xs["omega"]].copy(),
            poses=np.stack([x[xs["s"]], x[xs["d"]], x[xs["th"]]], axis=1),
            objective=float(sol["f"]),
            slacks=slacks,
            iterations=int(stats.get("iter_count", 0)),
            solve_time_ms=elapsed_ms,
        )


_cache: dict[tuple[int, Variant], CorrectionNLP] = {}
_cache_lock = threading.Lock()
_on_demand = [True]  # whether get_nlp builds a missing solver (build_on_demand)


def build_on_demand(allowed: bool) -> None:
    """Whether ``get_nlp`` builds a solver it has not got (the default) or raises
    ``SolversNotBuilt``: the service's workers build solvers only outside a request's deadline,
    when their pool asks (``api.workers``)."""
    _on_demand[0] = allowed


def get_nlp(steps: int, variant: Variant = "main") -> CorrectionNLP:
    """The compiled NLP for ``steps`` steps, built at first use and cached for the process
    (``SolversNotBuilt`` instead of a build when ``build_on_demand(False)``)."""
    key = (steps, variant)
    with _cache_lock:
        nlp = _cache.get(key)
        if nlp is None:
            if not _on_demand[0]:
                raise SolversNotBuilt((key,))
            nlp = _cache[key] = CorrectionNLP(steps, variant)
        return nlp


def build(keys: tuple[tuple[int, str], ...]) -> float:
    """Build the solvers ``keys`` that are not built yet, whatever ``build_on_demand`` says;
    the time [s]."""
    t0 = time.perf_counter()
    for steps, variant in keys:
        with _cache_lock:
            if (steps, variant) not in _cache:
                _cache[steps, cast(Variant, variant)] = CorrectionNLP(steps, cast(Variant, variant))
    return time.perf_counter() - t0


def cached_solvers() -> list[tuple[int, str]]:
    """The (steps, variant) pairs built so far in this process."""
    with _cache_lock:
        return sorted(_cache)
