"""Planner benchmark: solver build time, plan latency, infeasible-request latency, SLSQP peers,
the derived area of the optimised plan against the baselines, and warm replans.

Run from the repository root::

    .venv/bin/python bench/plan_bench.py [--starts 100] [--seed 0] [--peer-starts 10]
        [--warm-starts 6] [--warm-rounds 3]

Everything is measured in this one process, in this order: the solver builds first (a fresh
process, nothing else imported but numpy and the planner's NLP module), then the plan latency over
``--starts`` random start poses, the infeasible requests (cold, then warm), the SLSQP peers on the
first ``--peer-starts`` of the random starts, the baselines, and warm replans along the plans of
the first ``--warm-starts`` (bench/warm_replans.py). On a shared machine run it with
``OPENBLAS_NUM_THREADS=1``: SLSQP's BLAS threads otherwise fight other processes for the cores.
The results are printed as plain text tables and a final summary table with each measured number
next to its target. Each section is one function; ``main`` parses the arguments and calls them.

The SLSQP peer is an independent numpy implementation of the objective and the constraints of
``planner/planning/nlp.py``'s ``main`` variant, in single shooting over the per-step controls (v,
omega): the poses are rolled out from the controls instead of being decision variables. It is solved
with ``scipy.optimize.minimize(method="SLSQP")`` without ``jac``, so scipy differentiates the
objective and the constraints by forward finite differences. A second, fair peer
(bench/slsqp_exact.py) gives SLSQP the compiled NLP's objective and constraints in single shooting
with CasADi's exact gradient and Jacobian, so its ratio to IPOPT measures the solver alone. Only the
constants (softplus sharpness, start edge softness, smoothness and progress weights and their
normalisers, sub-steps, head and tolerance margins) are imported from planner/planning/nlp.py.
That the two are the same problem is checked on every peer start: the numpy objective at the
CasADi solution against the objective IPOPT reports, the SLSQP point against the compiled CasADi
NLP's own constraints and bounds (a warning is printed when they differ).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

_T_PROCESS = time.perf_counter()

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import bends, warm_replans  # noqa: E402
from bench._common import code_state, pct, slsqp  # noqa: E402
from bench.slsqp_exact import ExactSLSQPPeer  # noqa: E402

N_STEPS = 15
"""Step limit of every benchmarked request (the default Limits.max_steps)."""
PEER_ROUNDS = 3
"""Interleaved (CasADi solve, SLSQP solve) rounds per peer start; the best time of each counts."""


# ------------------------------------------------------------------------------------------------
# formatting helpers


def table(headers: list[str], rows: list[list[object]], title: str | None = None) -> str:
    """A plain-text table, columns aligned (numbers right, text left)."""
    cells = [[str(h) for h in headers]] + [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    numeric = [all(_is_num(r[i]) for r in rows) if rows else False for i in range(len(headers))]

    def line(r: list[str]) -> str:
        out = []
        for i, c in enumerate(r):
            out.append(c.rjust(widths[i]) if numeric[i] else c.ljust(widths[i]))
        return "  ".join(out).rstrip()

    sep = "  ".join("-" * w for w in widths)
    text = [line(cells[0]), sep] + [line(r) for r in cells[1:]]
    if title:
        text.insert(0, title)
    return "\n".join(text)


def _is_num(c: object) -> bool:
    return isinstance(c, int | float | np.floating | np.integer) and not isinstance(c, bool)


def _fmt(c: object) -> str:
    if isinstance(c, float | np.floating):
        c = float(c)
        if math.isnan(c):
            return "n/a"
        if math.isinf(c):
            return "inf"
        if abs(c) >= 100:
            return f"{c:.0f}"
        if abs(c) >= 10:
            return f"{c:.1f}"
        return f"{c:.2f}"
    return str(c)


def median(values: list[float]) -> float:
    """Median that tolerates inf entries (sorted middle, no interpolation across inf)."""
    if not values:
        return math.nan
    s = sorted(values)
    k = len(s)
    if k % 2:
        return float(s[k // 2])
    a, b = s[k // 2 - 1], s[k // 2]
    return float(b) if math.isinf(b) else float((a + b) / 2.0)


# ------------------------------------------------------------------------------------------------
# the SLSQP peer: the main NLP of planner/planning/nlp.py in numpy, single shooting over (v, omega)


class NumpyCorrectionNLP:
    """The ``main`` NLP of planner/planning/nlp.py for ``steps`` steps, in numpy, single shooting.

    Decision vector x = (v_0..v_{n-1}, omega_0..omega_{n-1}) in the NLP frame (shifted, mirrored
    roadway frame: the start is at s = 0, d = d0, heading th0 relative to the line). The poses
    are the exact arc rollout of the controls, so the multiple-shooting equality constraints of
    the CasADi NLP hold by construction and objective and inequalities are the same functions.
    """

    def __init__(self, steps: int, params: Any, bounds: Any) -> None:
        from planner.planning import nlp as cnlp
        from planner.planning import nlp_layout, nlp_terms

        self.n = steps
        self.m = cnlp.NLP_SUBSTEPS
        self.d0, self.th0 = params.d0, params.th0
        self.front, self.rear, self.half_w = params.front, params.rear, params.half_width
        self.gauge, self.radius = params.gauge, params.radius
        self.slip_l, self.slip_r = params.slip_left, params.slip_right
        self.hw = params.corridor_half_width
        self.b = bounds
        self.beta = nlp_terms.SOFTPLUS_SHARPNESS
        self.edge = nlp_terms.START_EDGE_SOFTNESS_M
        self.w_smooth = cnlp.SMOOTHNESS_WEIGHT
        self.w_progress = cnlp.PROGRESS_WEIGHT
        self.turn_scale, self.step_scale = cnlp.TURN_SCALE_RAD, cnlp.STEP_SCALE_M
        self.head_margin = nlp_layout.HEAD_MARGIN_M
        self.tol_margin = nlp_layout.TOL_MARGIN
        self.frac = np.arange(1, self.m + 1) / self.m  # (m,)
        self.n_evals = 0

    # --- kinematics ---------------------------------------------------------------------------
    def _roll(self, v: np.ndarray, om: np.ndarray) -> tuple[np.ndarray, ...]:
        """Step-start and step-end poses, and the sub-poses j/m of every step."""
        th_start = self.th0 + np.concatenate([[0.0], np.cumsum(om)[:-1]])
        chord = v * np.sinc(om / 2.0 / np.pi)
        mid = th_start + om / 2.0
        S = np.cumsum(chord * np.cos(mid))
        D = self.d0 + np.cumsum(chord * np.sin(mid))
        TH = th_start + om
        s_start = np.concatenate([[0.0], S[:-1]])
        d_start = np.concatenate([[self.d0], D[:-1]])
        vf = v[:, None] * self.frac[None, :]  # (n, m)
        wf = om[:, None] * self.frac[None, :]
        cf = vf * np.sinc(wf / 2.0 / np.pi)
        mf = th_start[:, None] + wf / 2.0
        fs = s_start[:, None] + cf * np.cos(mf)
        fd = d_start[:, None] + cf * np.sin(mf)
        fth = th_start[:, None] + wf
        return S, D, TH, fs, fd, fth

    def _softplus(self, x: np.ndarray) -> np.ndarray:
        bx = self.beta * x
        return (np.maximum(bx, 0.0) + np.log1p(np.exp(-np.abs(bx)))) / self.beta

    def _sigmoid(self, x: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 + np.tanh(x / (2.0 * self.edge)))

    # --- objective ----------------------------------------------------------------------------
    def objective(self, x: np.ndarray) -> float:
        self.n_evals += 1
        n, m = self.n, self.m
        v, om = x[:n], x[n:]
        S, D, TH, _fs, fd, fth = self._roll(v, om)
        hw, sp = self.hw, self._softplus
        # front corners at every sub-pose, weighted by the sub-step length
        sth, cth = np.sin(fth), np.cos(fth)
        area = 0.0
        for side in (1.0, -1.0):
            cd = fd + self.front * sth + side * self.half_w * cth
            area += float(np.sum((v[:, None] / m) * (sp(cd - hw) + sp(-cd - hw))))
        # rear corners at step ends, outside the (smooth) start footprint
        c0, s0 = math.cos(self.th0), math.sin(self.th0)
        cT, sT = np.cos(TH), np.sin(TH)
        for side in (1.0, -1.0):
            cs = S - self.rear * cT - side * self.half_w * sT
            cd = D - self.rear * sT + side * self.half_w * cT
            u = c0 * cs + s0 * (cd - self.d0)
            w = -s0 * cs + c0 * (cd - self.d0)
            sg = self._sigmoid
            inside0 = sg(self.front - u) * sg(u + self.rear) * sg(self.half_w - w)
            inside0 = inside0 * sg(self.half_w + w)
            area += float(np.sum(v * (sp(cd - hw) + sp(-cd - hw)) * (1.0 - inside0)))
        om_prev = np.concatenate([om[:1], om[:-1]])
        v_prev = np.concatenate([v[:1], v[:-1]])
        smooth = (
            self.w_smooth
            * (
                np.sum(((om - om_prev) / self.turn_scale) ** 2)
                + np.sum(((v - v_prev) / self.step_scale) ** 2)
            )
            / max(n, 1)
        )
        progress = -self.w_progress * float(np.sum(v)) / (self.step_scale * max(n, 1))
        return area + float(smooth) + progress

    # --- constraints (scipy convention: ineq(x) >= 0, eq(x) == 0) ------------------------------
    def ineq(self, x: np.ndarray) -> np.ndarray:
        n, b = self.n, self.b
        v, om = x[:n], x[n:]
        S, D, TH, _fs, fd, fth = self._roll(v, om)
        wl = (2.0 * v - om * self.gauge) / (2.0 * self.radius * (1.0 - self.slip_l))
        wr = (2.0 * v + om * self.gauge) / (2.0 * self.radius * (1.0 - self.slip_r))
        rows = [b.wheel_max - wl, b.wheel_max + wl, b.wheel_max - wr, b.wheel_max + wr]
        if n > 1:
            dw = np.diff(om)
            rows += [b.turn_change_max - dw, b.turn_change_max + dw]
        if b.follow_on:
            # the first follow-on step turns by -TH_n: its change from the last turn is
            # omega_{n-1} + TH_n, within the turn-change limit
            fo = om[-1] + TH[-1]
            rows += [np.array([b.turn_change_max - fo, b.turn_change_max + fo])]
        lat, head = b.lateral_tol - self.tol_margin, b.heading_tol - self.tol_margin
        rows.append(np.array([lat - D[-1], lat + D[-1], head - TH[-1], head + TH[-1]]))
        if not b.head_may_cross:
            rows.append((fd + self.front * np.sin(fth)).ravel() - self.head_margin)
        if math.isfinite(b.along_min):
            rows.append(np.array([S[-1] - b.along_min - self.tol_margin]))
        if math.isfinite(b.along_max):
            rows.append(np.array([b.along_max - self.tol_margin - S[-1]]))
        return np.concatenate(rows)

    def eq(self, x: np.ndarray) -> np.ndarray:
        n = self.n
        v, om = x[:n], x[n:]
        return np.concatenate([v[1:] - v[0], om[1:] - om[0]])

    def scipy_bounds(self) -> list[tuple[float, float]]:
        b = self.b
        turns = [(-b.turn_max, b.turn_max)] * self.n
        return [(b.v_min, b.v_max)] * self.n + turns

    def max_violation(self, x: np.ndarray) -> float:
        """Largest violation of any bound or constraint [native units]."""
        lo = np.array([lb for lb, _ in self.scipy_bounds()])
        hi = np.array([ub for _, ub in self.scipy_bounds()])
        viol = [np.max(np.maximum(lo - x, 0.0)), np.max(np.maximum(x - hi, 0.0))]
        viol.append(float(np.max(np.maximum(-self.ineq(x), 0.0))))
        if self.b.constant_controls and self.n > 1:
            viol.append(float(np.max(np.abs(self.eq(x)))))
        return float(max(viol))

    def solve(self, guess_v: np.ndarray, guess_omega: np.ndarray) -> dict[str, object]:
        lo = np.array([lb for lb, _ in self.scipy_bounds()])
        hi = np.array([ub for _, ub in self.scipy_bounds()])
        x0 = np.clip(np.concatenate([guess_v, guess_omega]), lo, hi)
        cons: list[dict[str, Any]] = [{"type": "ineq", "fun": self.ineq}]
        if self.b.constant_controls and self.n > 1:
            cons.append({"type": "eq", "fun": self.eq})
        self.n_evals = 0
        out = slsqp(self.objective, x0, self.scipy_bounds(), cons, self.max_violation)
        out["evals"] = self.n_evals
        return out


def casadi_check(
    nlp: Any, params: Any, bounds: Any, v: np.ndarray, om: np.ndarray
) -> tuple[float, float]:
    """Cross-check of the peer against the compiled CasADi NLP (its oracle and bounds):
    (largest violation of the CasADi NLP's bounds and constraints at the rolled-out controls,
    largest difference between the peer's and the CasADi NLP's bounds on v and omega)."""
    xs = nlp.layout.x
    x = nlp.shooting_point(params, v, om)
    box = nlp.box(bounds)
    _f, g = nlp.oracle(x, params.vector())
    g = np.asarray(g).ravel()
    viol = max(
        float(np.max(box.lbx - x)),
        float(np.max(x - box.ubx)),
        float(np.max(box.lbg - g)),
        float(np.max(g - box.ubg)),
        0.0,
    )
    peer_b = np.array(NumpyCorrectionNLP(v.size, params, bounds).scipy_bounds())
    lbx = np.concatenate([box.lbx[xs["v"]], box.lbx[xs["omega"]]])
    ubx = np.concatenate([box.ubx[xs["v"]], box.ubx[xs["omega"]]])
    bdiff = float(np.max(np.abs(np.r_[peer_b[:, 0] - lbx, peer_b[:, 1] - ubx])))
    return viol, bdiff


# ------------------------------------------------------------------------------------------------
# the benchmark, one function per section


def arc_guess(request: Any, frame: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The initial guess planning.plan() gives the first n-step solve: the arc heuristic's
    controls, truncated or padded to n (full steps, no turn), mirrored into the NLP frame."""
    from planner.planning.baselines import arc_policy, controls
    from planner.planning.candidates import fit

    gv, gw = controls(request, arc_policy(request))
    sign = -1.0 if frame.mirror else 1.0
    return fit(gv, n, request.limits.max_step_m), fit(sign * gw, n, 0.0)


def verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


@dataclass
class BuildTimes:
    """Section 1 [s]."""

    import_nlp: float
    main: float
    elastic: float
    import_rest: float


def measure_build() -> BuildTimes:
    """Section 1, measured before anything else of the planner is imported."""
    t0 = time.perf_counter()
    from planner.planning import nlp as cnlp

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    cnlp.get_nlp(N_STEPS)
    t_main = time.perf_counter() - t0
    t0 = time.perf_counter()
    cnlp.get_nlp(N_STEPS, "elastic")
    t_elastic = time.perf_counter() - t0
    # the rest of the planner (shapely etc.) only now
    t0 = time.perf_counter()
    import shapely  # noqa: F401

    from planner.planning import assemble, search  # noqa: F401
    from planner.planning.baselines import BASELINES  # noqa: F401
    from tests.common import ROADWAY, request_in_road_frame  # noqa: F401

    return BuildTimes(t_import, t_main, t_elastic, time.perf_counter() - t0)


def print_header(args: argparse.Namespace, load_start: tuple[float, float, float]) -> None:
    import casadi
    import shapely

    print("Planner benchmark (bench/plan_bench.py)")
    print(
        f"machine: nproc={os.cpu_count()}  python {platform.python_version()}  "
        f"casadi {casadi.__version__}  numpy {np.__version__}  shapely {shapely.__version__}  "
        f"load avg at start {load_start[0]:.2f}"
    )
    print(f"code: {code_state('planner')}")
    print(
        f"args: --starts {args.starts} --seed {args.seed} --peer-starts {args.peer_starts} "
        f"--infeasible {args.infeasible}; N = {N_STEPS}"
    )
    print()


def print_build(build: BuildTimes) -> None:
    print(
        table(
            ["what", "wall [s]"],
            [
                ["import planner.planning.nlp (casadi)", build.import_nlp],
                [f"get_nlp({N_STEPS}) first call (build main)", build.main],
                [f'get_nlp({N_STEPS}, "elastic") first call (build elastic)', build.elastic],
                ["import shapely + rest of planner", build.import_rest],
            ],
            title="1. Solver build (fresh process, timed before anything else)",
        )
    )
    print()


@dataclass
class Latency:
    """Section 2: the random starts, their requests and plans (None: no plan), and timings."""

    starts: list[tuple[float, float, float]]
    requests: list[Any]
    plans: list[Any]
    outcomes: dict[str, int]
    total_ms: list[float] = field(default_factory=list)
    """plan() wall time, its exact scoring included."""
    no_scoring_ms: list[float] = field(default_factory=list)
    """plan() minus its internal exact scoring."""
    first_ms: list[float] = field(default_factory=list)
    """The first candidate alone: main NLP, N steps, arc guess."""
    score_ms: list[float] = field(default_factory=list)
    """Standalone geometry.score on the returned plan's controls."""


def section_latency(args: argparse.Namespace, rng: np.random.Generator) -> Latency:
    """Section 2: plan latency over random starts, with the cached solvers."""
    from planner.model.errors import PlanInfeasible, SolverFailed
    from planner.planning import assemble, geometry, search
    from planner.planning.nlp import get_nlp
    from tests.common import ROADWAY, request_in_road_frame

    starts = [
        (float(rng.uniform(-5.0, 5.0)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-12, 12)))
        for _ in range(args.starts)
    ]
    requests = [request_in_road_frame(s, d, h, roadway=ROADWAY) for s, d, h in starts]

    # Time spent inside the exact scoring that plan() does for every verified candidate
    # (planner.planning.assemble.make_plan -> swept_region, area_metrics, cut_areas): wrapped
    # here for the breakdown only (a region left for its first read costs nothing here).
    score_clock = {"t": 0.0, "calls": 0}
    scorers = {
        name: getattr(assemble, name) for name in ("swept_region", "area_metrics", "cut_areas")
    }

    def timed(f: Any) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                score_clock["t"] += time.perf_counter() - t
                score_clock["calls"] += 1

        return wrapper

    for name, f in scorers.items():
        setattr(assemble, name, timed(f))

    # first plan after the build (IPOPT's first call, numpy/shapely first use), then warm the
    # "fewer steps" solvers plan() also uses when the best plan cuts nothing (see notes)
    t0 = time.perf_counter()
    with contextlib.suppress(PlanInfeasible, SolverFailed):
        search.plan(request_in_road_frame(0.0, 1.2, 5.0))
    t_first_plan = time.perf_counter() - t0
    n_few = search.fewer_steps(N_STEPS, search.PlannerOptions())
    t0 = time.perf_counter()
    get_nlp(n_few)
    get_nlp(n_few, "elastic")
    t_build_few = time.perf_counter() - t0

    out = Latency(
        starts, requests, [], {"ok": 0, "PlanInfeasible": 0, "SolverFailed": 0, "other error": 0}
    )
    nlp_ms: list[float] = []  # sum of the NLP solves inside plan()
    inplan_score_ms: list[float] = []
    n_cands: list[int] = []
    cpu_ms: list[float] = []  # CPU time of this process during plan() (load-insensitive)
    few_taken = few_won = 0
    fail_notes: list[str] = []
    for (s, d, h), req in zip(starts, requests, strict=True):
        score_clock["t"] = 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        where = f"s={s:+.2f} d={d:+.3f} h={h:+.2f}"
        try:
            p = search.plan(req)
        except PlanInfeasible as e:
            out.outcomes["PlanInfeasible"] += 1
            out.plans.append(None)
            fail_notes.append(f"{where}: PlanInfeasible: {e.message}")
            continue
        except SolverFailed as e:
            out.outcomes["SolverFailed"] += 1
            out.plans.append(None)
            fail_notes.append(f"{where}: SolverFailed ({e.status})")
            continue
        except Exception as e:
            out.outcomes["other error"] += 1
            out.plans.append(None)
            fail_notes.append(f"{where}: {type(e).__name__}: {e}")
            continue
        dt = (time.perf_counter() - t0) * 1e3
        cpu_ms.append((time.process_time() - c0) * 1e3)
        out.outcomes["ok"] += 1
        out.plans.append(p)
        out.total_ms.append(dt)
        inplan_score_ms.append(score_clock["t"] * 1e3)
        out.no_scoring_ms.append(dt - score_clock["t"] * 1e3)
        nlp_ms.append(sum(c.solve_time_ms for c in p.solver.candidates))
        out.first_ms.append(p.solver.candidates[0].solve_time_ms)
        if any(c.steps == n_few for c in p.solver.candidates):
            few_taken += 1
        few_won += p.metrics.transition_steps < N_STEPS
        n_cands.append(len(p.solver.candidates))
        t0 = time.perf_counter()
        geometry.score(
            p.request.start.as_tuple(), p.v, p.omega, p.request.vehicle, p.request.roadway
        )
        out.score_ms.append((time.perf_counter() - t0) * 1e3)
    for name, f in scorers.items():
        setattr(assemble, name, f)

    def lat_row(name: str, xs: list[float]) -> list[object]:
        return [name, pct(xs, 50), pct(xs, 95), max(xs) if xs else math.nan]

    print(
        table(
            ["per request (ok plans)", "p50 [ms]", "p95 [ms]", "max [ms]"],
            [
                lat_row("plan() total (its exact scoring included)", out.total_ms),
                lat_row("plan() total, CPU time of this process", cpu_ms),
                lat_row("plan() minus its internal exact scoring", out.no_scoring_ms),
                lat_row("  of which NLP solves (sum of candidates)", nlp_ms),
                lat_row("    first candidate alone (main, N = 15)", out.first_ms),
                lat_row("  exact scoring inside plan() (all candidates)", inplan_score_ms),
                lat_row("geometry.score on the returned plan's controls", out.score_ms),
            ],
            title=(
                f"2. Plan latency, cached solvers: {args.starts} random starts, |d| <= 1 m, "
                f"|heading| <= 12 deg, s in [-5, 5] m (seed {args.seed})"
            ),
        )
    )
    cand_hist = {k: n_cands.count(k) for k in sorted(set(n_cands))}
    print(
        "outcomes: "
        + ", ".join(f"{k} {v}" for k, v in out.outcomes.items())
        + f"; NLP candidates per ok plan: {cand_hist}"
    )
    print(
        f"tie-breaking candidate ({n_few} steps) solved on {few_taken} of "
        f"{out.outcomes['ok']} plans; a plan with fewer than {N_STEPS} steps chosen on {few_won}"
    )
    print(
        f"first plan() after the build: {t_first_plan * 1e3:.0f} ms; building the "
        f"{n_few}-step main+elastic solvers plan() uses on zero-overcut plans: "
        f"{t_build_few * 1e3:.0f} ms (done before the loop)"
    )
    for note in fail_notes:
        print("  failed start: " + note)
    print()
    return out


@dataclass
class Infeasible:
    """Section 3: latencies [ms] and outcomes of the infeasible requests, cold then warm."""

    cold: list[float]
    warm: list[float]
    cold_kinds: dict[str, int]
    warm_kinds: dict[str, int]


def section_infeasible(args: argparse.Namespace, rng: np.random.Generator) -> Infeasible:
    """Section 3: infeasible requests, cold (first time each) then warm (second time).

    The head may not cross: the head must stay on its side, so |heading towards the line| <=
    asin(d / a) and d can at best decay like exp(-s / a) (a = 5 m): from |d| >= 0.6 m, heading
    away from the line, 15 steps of <= 0.8 m cannot reach the 0.01 m tolerance.
    """
    from planner.model.errors import PlanInfeasible, SolverFailed
    from planner.model.problem import Requirements
    from planner.planning import nlp as cnlp
    from planner.planning import search
    from tests.common import request_in_road_frame

    no_cross = Requirements(head_may_cross_centre_line=False)
    inf_starts = []
    for _ in range(args.infeasible):
        side = float(rng.choice([-1.0, 1.0]))
        inf_starts.append(
            (
                float(rng.uniform(-5, 5)),
                side * float(rng.uniform(0.6, 1.0)),
                side * float(rng.uniform(0.0, 12.0)),
            )
        )
    inf_requests = [request_in_road_frame(s, d, h, requirements=no_cross) for s, d, h in inf_starts]

    # per-solve log of what plan() does on an infeasible request (wrapped for the breakdown)
    solve_log: list[tuple[int, str, str, float]] = []
    _solve = cnlp.CorrectionNLP.solve

    def logged_solve(self: Any, *a: Any, **k: Any) -> Any:
        res = _solve(self, *a, **k)
        solve_log.append((self.steps, self.variant, res.status, res.solve_time_ms))
        return res

    cnlp.CorrectionNLP.solve = logged_solve  # type: ignore[method-assign]
    before = set(cnlp.cached_solvers())

    def run_infeasible() -> tuple[list[float], dict[str, int], list[list[tuple[Any, ...]]]]:
        times, kinds, logs = [], {"PlanInfeasible": 0, "SolverFailed": 0, "plan": 0, "other": 0}, []
        for req in inf_requests:
            solve_log.clear()
            t0 = time.perf_counter()
            try:
                search.plan(req)
                kinds["plan"] += 1
            except PlanInfeasible:
                kinds["PlanInfeasible"] += 1
            except SolverFailed:
                kinds["SolverFailed"] += 1
            except Exception:
                kinds["other"] += 1
            times.append((time.perf_counter() - t0) * 1e3)
            logs.append(list(solve_log))
        return times, kinds, logs

    cold, cold_kinds, cold_logs = run_infeasible()
    built = sorted(set(cnlp.cached_solvers()) - before)
    warm, warm_kinds, warm_logs = run_infeasible()
    cnlp.CorrectionNLP.solve = _solve  # type: ignore[method-assign]

    def breakdown(logs: list[list[tuple[Any, ...]]]) -> tuple[float, float, float, float]:
        main15 = [t for lg in logs for (n, var, _st, t) in lg if n == N_STEPS and var == "main"]
        el = [sum(t for (_n, var, _st, t) in lg if var == "elastic") for lg in logs]
        cnt = [len(lg) for lg in logs]
        return pct(main15, 50), max(main15) if main15 else math.nan, pct(el, 50), pct(cnt, 50)

    def row(
        name: str, times: list[float], kinds: dict[str, int], b: tuple[float, ...]
    ) -> list[Any]:
        return [
            name,
            pct(times, 50),
            pct(times, 95),
            max(times),
            f"{kinds['PlanInfeasible']}/{len(times)}",
            _kinds(kinds),
            f"{b[0]:.0f}/{b[1]:.0f}",
            b[2],
            b[3],
        ]

    print(
        table(
            [
                "pass",
                "p50 [ms]",
                "p95 [ms]",
                "max [ms]",
                "PlanInfeasible",
                "other outcome",
                "main-15 solve p50/max [ms]",
                "elastic solves p50 [ms]",
                "NLP solves p50",
            ],
            [
                row("cold (first time each)", cold, cold_kinds, breakdown(cold_logs)),
                row("warm (second time)", warm, warm_kinds, breakdown(warm_logs)),
            ],
            title=(
                f"3. Infeasible requests: {len(inf_requests)} starts, head_may_cross_centre_line"
                "=False, 0.6 <= |d| <= 1 m, heading 0..12 deg away from the line"
            ),
        )
    )
    built_times = ", ".join(
        f"{n}/{v} {cnlp.get_nlp(n, v).build_time_s * 1e3:.0f} ms"  # type: ignore[arg-type]
        for n, v in built
    )
    print(f"solvers built during the cold pass (steps/variant build time): {built_times or 'none'}")
    statuses: dict[str, int] = {}
    for lg in warm_logs:
        for n, var, st, _t in lg:
            if n == N_STEPS and var == "main":
                statuses[st] = statuses.get(st, 0) + 1
    print(f"status of the first (main, {N_STEPS}-step) solve on these requests: {statuses}")
    if warm_logs:
        seq = ", ".join(f"{var} {n} {t:.0f} ms" for n, var, _st, t in warm_logs[0])
        print(f"warm NLP solves of the first request, in order: {seq}")
    print()
    return Infeasible(cold, warm, cold_kinds, warm_kinds)


@dataclass
class Peers:
    """Section 4: the SLSQP peers against IPOPT."""

    n: int
    ratios: list[float]
    """SLSQP with finite differences / CasADi wall time, per start."""
    exact_ratios: list[float]
    """SLSQP with CasADi's exact derivatives / CasADi wall time, per start."""
    cpu_ratios: list[float]
    better_or_equal: int
    """Starts where IPOPT's objective is equal to or better than the FD peer's."""
    converged: int
    same_problem: bool
    """Whether the numpy peer poses the same NLP as planner/planning/nlp.py."""


def section_peers(args: argparse.Namespace, lat: Latency) -> Peers:
    """Section 4: both SLSQP peers and the cached CasADi NLP on the first plannable starts."""
    from planner.planning.candidates import nlp_frame
    from planner.planning.nlp import get_nlp

    peer_rows = []
    ratios: list[float] = []
    cpu_ratios: list[float] = []
    better_or_equal = 0
    peer_ok = 0
    check_err = 0.0
    max_bdiff = 0.0
    max_viol_in_cas = 0.0
    exact_ratios: list[float] = []
    exact_ok = exact_equal = 0
    nlp15 = get_nlp(N_STEPS)
    peer_idx = [i for i, p in enumerate(lat.plans) if p is not None][: args.peer_starts]
    for i in peer_idx:
        req = lat.requests[i]
        frame = nlp_frame(req)
        gv, gw = arc_guess(req, frame, N_STEPS)
        peer = NumpyCorrectionNLP(N_STEPS, frame.params, frame.bounds)
        exact_peer = ExactSLSQPPeer(nlp15, frame.params, frame.bounds)
        # interleaved rounds, best of each: the machine is shared and noise only adds time
        cas_times, cas_cpu, runs, exact_runs = [], [], [], []
        for _ in range(PEER_ROUNDS):
            t0, c0 = time.perf_counter(), time.process_time()
            res = nlp15.solve(frame.params, frame.bounds, gv, gw)
            cas_times.append(time.perf_counter() - t0)
            cas_cpu.append(time.process_time() - c0)
            runs.append(peer.solve(gv, gw))
            exact_runs.append(exact_peer.solve(gv, gw))
        t_cas = min(cas_times)
        exact = exact_runs[0]
        t_exact = min(float(r["time_s"]) for r in exact_runs)  # type: ignore[arg-type]
        exact_ratios.append(t_exact / t_cas)
        exact_ok += bool(exact["success"])
        f_exact = float(exact["objective"])  # type: ignore[arg-type]
        out: dict[str, Any] = runs[0]
        out["time_s"] = min(float(r["time_s"]) for r in runs)  # type: ignore[arg-type]
        out["cpu_s"] = min(float(r["cpu_s"]) for r in runs)  # type: ignore[arg-type]
        x_cas = np.concatenate([res.v, res.omega])
        f_cas = peer.objective(x_cas)  # CasADi's controls, scored by the numpy objective
        check_err = max(check_err, abs(f_cas - res.objective))
        viol_cas = peer.max_violation(x_cas)
        f_peer = float(out["objective"])
        try:  # the peer's point against the compiled CasADi NLP itself
            viol_in_cas, bdiff = casadi_check(
                nlp15, frame.params, frame.bounds, out["x"][:N_STEPS], out["x"][N_STEPS:]
            )
        except Exception:
            viol_in_cas, bdiff = math.nan, math.nan
        max_bdiff = max(max_bdiff, bdiff) if not math.isnan(bdiff) else max_bdiff
        max_viol_in_cas = max(max_viol_in_cas, viol_in_cas)
        tol = 1e-6 * max(1.0, abs(f_peer))
        feasible_peer = out["violation"] <= 1e-6
        ok_obj = f_cas <= f_peer + tol or not feasible_peer
        better_or_equal += bool(ok_obj and res.success)
        peer_ok += bool(out["success"])
        ratio = out["time_s"] / t_cas
        ratios.append(ratio)
        cpu_ratio = out["cpu_s"] / max(min(cas_cpu), 1e-6)
        cpu_ratios.append(cpu_ratio)
        exact_equal += bool(res.success and f_cas <= f_exact + tol)
        _s, d, h = lat.starts[i]
        peer_rows.append(
            [
                f"{d:+.2f} m {h:+.1f} deg",
                t_cas * 1e3,
                out["time_s"] * 1e3,
                ratio,
                t_exact * 1e3,
                t_exact / t_cas,
                cpu_ratio,
                f"{f_cas:.6g}",
                f"{f_peer:.6g}",
                f"{f_exact:.6g}",
                f"{f_peer - f_cas:+.1e}",
                f"{out['violation']:.1e}",
                f"{viol_cas:.1e}",
                "yes" if out["success"] else f"no ({out['message'][:28]})",
                out["nit"],
                out["evals"],
            ]
        )
    print(
        table(
            [
                "start (d, heading)",
                "CasADi [ms]",
                "SLSQP FD [ms]",
                "FD ratio",
                "SLSQP exact [ms]",
                "exact ratio",
                "FD CPU ratio",
                "f CasADi",
                "f SLSQP FD",
                "f SLSQP exact",
                "f FD-CasADi",
                "SLSQP viol",
                "CasADi viol",
                "SLSQP converged",
                "nit",
                "f evals",
            ],
            peer_rows,
            title=(
                f"4. SLSQP peers (single shooting; finite differences, and CasADi's exact "
                f"gradient and Jacobian) vs the cached CasADi NLP get_nlp({N_STEPS}).solve, "
                "same params/bounds/guess"
            ),
        )
    )
    print(
        "SLSQP FD: numpy objective and constraints, scipy's forward differences; SLSQP exact: "
        "the compiled NLP's own oracle in single shooting, CasADi gradient and Jacobian "
        f"(bench/slsqp_exact.py); exact peer converged {exact_ok}/{len(peer_idx)}, IPOPT's "
        f"objective equal or better on {exact_equal}/{len(peer_idx)}"
    )
    print(
        f"numpy objective at the CasADi solution vs IPOPT's reported objective: max |diff| = "
        f"{check_err:.1e}; SLSQP points checked in the compiled CasADi NLP: largest violation "
        f"{max_viol_in_cas:.1e}; v/omega bounds differ by at most {max_bdiff:.1e}"
    )
    print(
        "f = surrogate area + smoothness - progress reward (lower is better); 'viol' = largest "
        f"bound/constraint violation of the returned point; wall time: best of {PEER_ROUNDS} "
        "interleaved rounds each; CPU ratio: the same with process CPU time"
    )
    same = check_err <= 1e-6 and max_bdiff <= 1e-12 and max_viol_in_cas <= 1e-6
    if not same:
        print(
            "WARNING: the numpy peer no longer poses the same NLP as planner/planning/nlp.py "
            "(objective, bounds or constraints differ): update NumpyCorrectionNLP"
        )
    print()
    return Peers(len(peer_idx), ratios, exact_ratios, cpu_ratios, better_or_equal, peer_ok, same)


def section_baselines(lat: Latency) -> dict[str, tuple[float, float]]:
    """Section 5: derived area of the optimised plans against the baselines'; per baseline
    (median ratio, sum ratio) of baseline to optimal derived area."""
    from planner.planning.baselines import BASELINES

    base_rows = []
    ratios: dict[str, tuple[float, float]] = {}
    for name, fn in BASELINES.items():
        rs: list[float] = []
        n_considered = n_opt_better = n_opt_worse = n_zero_opt = 0
        steps_over = 0
        areas_b, areas_o = [], []
        for req, p in zip(lat.requests, lat.plans, strict=True):
            if p is None:
                continue
            bp = fn(req)
            a_b, a_o = bp.metrics.derived_area_m2, p.metrics.derived_area_m2
            if bp.metrics.transition_steps > N_STEPS:
                steps_over += 1
            if a_b <= 0.01:
                continue
            n_considered += 1
            areas_b.append(a_b)
            areas_o.append(a_o)
            if a_o <= 1e-9:
                n_zero_opt += 1
                rs.append(math.inf)
            else:
                rs.append(a_b / a_o)
            n_opt_better += a_o < a_b - 1e-9
            n_opt_worse += a_o > a_b + 1e-9
        sum_ratio = sum(areas_b) / sum(areas_o) if sum(areas_o) > 0 else math.inf
        ratios[name] = (median(rs), sum_ratio)
        base_rows.append(
            [
                name,
                n_considered,
                median(areas_b),
                median(areas_o),
                median(rs),
                sum_ratio,
                n_zero_opt,
                n_opt_better,
                n_opt_worse,
                steps_over,
            ]
        )
    n_plans = sum(p is not None for p in lat.plans)
    print(
        table(
            [
                "baseline",
                "starts used",
                "median base [m^2]",
                "median optimal [m^2]",
                "median ratio base/opt",
                "sum base / sum opt",
                "opt = 0",
                "opt smaller",
                "opt larger",
                f"base > {N_STEPS} steps",
            ],
            base_rows,
            title=(
                f"5. Derived area, optimised plan vs baselines ({n_plans} starts with a plan; "
                "used: baseline derived area > 0.01 m^2)"
            ),
        )
    )
    print(
        "ratio = baseline / optimal derived area (inf where the optimum cuts nothing); the "
        "baselines ignore the step limit (up to 4 N steps)"
    )
    print()
    return ratios


def section_warm_replans(args: argparse.Namespace, lat: Latency) -> warm_replans.WarmReplanResult:
    """Section 6: warm replans along the plans of the first starts (bench/warm_replans.py)."""
    warm_starts = [
        lat.starts[i]
        for i, p in enumerate(lat.plans)
        if p is not None and p.metrics.transition_steps > 1
    ][: args.warm_starts]
    replans = warm_replans.run(warm_starts, args.warm_rounds)
    print(
        table(
            ["replan from 1 cm / 0.1 deg off the previous path", "p50 [ms]", "p95 [ms]", "n"],
            warm_replans.rows(replans),
            title=(
                f"6. Warm replans: from the pose after every transition step of the plans of "
                f"{len(warm_starts)} starts, cold and warm interleaved, {args.warm_rounds} rounds"
            ),
        )
    )
    print(warm_replans.areas_note(replans))
    print()
    return replans


def summary_rows(
    args: argparse.Namespace,
    build: BuildTimes,
    lat: Latency,
    inf: Infeasible,
    peers: Peers,
    base: dict[str, tuple[float, float]],
    replans: warm_replans.WarmReplanResult,
) -> list[list[object]]:
    """The summary of sections 1-6: each measured number next to its target."""
    nan2 = (math.nan, math.nan)
    ex, tot, first, score = lat.no_scoring_ms, lat.total_ms, lat.first_ms, lat.score_ms
    cold, warm = inf.cold, inf.warm
    n_peer, ratio_med = peers.n, median(peers.ratios)
    inf_max = max(warm) if warm else math.nan
    all_infeasible = inf.cold_kinds["PlanInfeasible"] == len(cold) and inf.warm_kinds[
        "PlanInfeasible"
    ] == len(warm)
    return [
        ["build main get_nlp(15) [s]", f"{build.main:.2f}", "<= 1", verdict(build.main <= 1)],
        [
            "build elastic get_nlp(15) [s]",
            f"{build.elastic:.2f}",
            "<= 1",
            verdict(build.elastic <= 1),
        ],
        [
            "plan p50, excl. exact scoring [ms]",
            f"{pct(ex, 50):.1f}",
            "<= 15",
            verdict(pct(ex, 50) <= 15),
        ],
        [
            "plan p95, excl. exact scoring [ms]",
            f"{pct(ex, 95):.1f}",
            "<= 40",
            verdict(pct(ex, 95) <= 40),
        ],
        [
            "plan p95, exact scoring incl. (plan() total) [ms]",
            f"{pct(tot, 95):.1f}",
            "<= 70",
            verdict(pct(tot, 95) <= 70),
        ],
        ["plan p50, plan() total [ms] (info)", f"{pct(tot, 50):.1f}", "-", "-"],
        [
            "one N = 15 NLP solve p50 / p95 [ms] (info)",
            f"{pct(first, 50):.1f} / {pct(first, 95):.1f}",
            "-",
            "-",
        ],
        [
            "exact scoring alone p50 / p95 [ms] (info)",
            f"{pct(score, 50):.1f} / {pct(score, 95):.1f}",
            "-",
            "-",
        ],
        [
            "random starts without a plan",
            f"{args.starts - lat.outcomes['ok']}/{args.starts}",
            "reported",
            f"{lat.outcomes['PlanInfeasible']} infeasible, {lat.outcomes['SolverFailed']} failed",
        ],
        [
            "infeasible answered, warm max [ms]",
            f"{inf_max:.0f}",
            "<= 150",
            verdict(inf_max <= 150 and inf.warm_kinds["PlanInfeasible"] == len(warm)),
        ],
        [
            "infeasible answered, warm p50 / p95 [ms]",
            f"{pct(warm, 50):.0f} / {pct(warm, 95):.0f}",
            "<= 150",
            verdict(pct(warm, 95) <= 150),
        ],
        [
            "infeasible answered, cold p50 / p95 / max [ms]",
            f"{pct(cold, 50):.0f} / {pct(cold, 95):.0f} / {max(cold):.0f}",
            "<= 150",
            verdict(max(cold) <= 150),
        ],
        [
            "PlanInfeasible raised (cold, warm)",
            f"{inf.cold_kinds['PlanInfeasible']}/{len(cold)}, "
            f"{inf.warm_kinds['PlanInfeasible']}/{len(warm)}",
            "all",
            verdict(all_infeasible),
        ],
        [
            "SLSQP FD / CasADi wall time, median (min) [x]",
            f"{ratio_med:.1f} ({min(peers.ratios) if peers.ratios else math.nan:.1f})",
            ">= 30",
            verdict(ratio_med >= 30),
        ],
        [
            "SLSQP exact-derivative / CasADi wall time, median (min) [x] (info: the solver)",
            f"{median(peers.exact_ratios):.1f} "
            f"({min(peers.exact_ratios) if peers.exact_ratios else math.nan:.1f})",
            "-",
            "-",
        ],
        [
            "CasADi objective equal or better",
            f"{peers.better_or_equal}/{n_peer}",
            f"{n_peer}/{n_peer}",
            verdict(peers.better_or_equal == n_peer)
            if peers.same_problem
            else "INVALID: peer != NLP",
        ],
        ["SLSQP / CasADi CPU time, median (info)", f"{median(peers.cpu_ratios):.1f}", "-", "-"],
        ["SLSQP converged", f"{peers.converged}/{n_peer}", "(info)", "-"],
        [
            "arc / optimal derived area, median",
            f"{base.get('arc', nan2)[0]:.2f}",
            ">= 2",
            verdict(base.get("arc", nan2)[0] >= 2),
        ],
        [
            "arc / optimal derived area, sum over those starts (info)",
            f"{base.get('arc', nan2)[1]:.2f}",
            "-",
            "-",
        ],
        [
            "pure_pursuit / optimal derived area, median",
            f"{base.get('pure_pursuit', nan2)[0]:.2f}",
            "(info)",
            "-",
        ],
        *warm_summary(replans),
    ]


def warm_summary(replans: warm_replans.WarmReplanResult) -> list[list[object]]:
    """The warm-replan rows of the summary (section 6)."""
    return [
        [
            "warm replan p50 / p95 [ms]",
            f"{pct(replans.warm_ms, 50):.1f} / {pct(replans.warm_ms, 95):.1f}",
            "<= 5 / <= 10",
            verdict(pct(replans.warm_ms, 50) <= 5 and pct(replans.warm_ms, 95) <= 10),
        ],
        [
            "warm replan CPU p50 / p95 [ms] (info: steadier under load)",
            f"{pct(replans.warm_cpu_ms, 50):.1f} / {pct(replans.warm_cpu_ms, 95):.1f}",
            "-",
            "-",
        ],
        [
            "warm replan + its swept region read, p50 / p95 [ms] (info)",
            f"{pct(replans.with_region_ms, 50):.1f} / {pct(replans.with_region_ms, 95):.1f}",
            "-",
            f"region deferred on {replans.deferred}/{len(replans.warm_ms)}",
        ],
        [
            "warm replan along plans that cut nothing, p50 / p95 [ms] (info)",
            f"{pct(replans.clean_ms, 50):.1f} / {pct(replans.clean_ms, 95):.1f}",
            "-",
            f"{len(replans.clean_ms)} of {len(replans.warm_ms)}",
        ],
        [
            "warm / cold replan p50 [x] (info)",
            f"{warm_replans.median_ratio(replans):.2f}",
            "-",
            "-",
        ],
        [
            "warm replan never worse than cold (exact area, 1e-6 m^2)",
            f"{replans.cases - replans.worse}/{replans.cases}",
            "all",
            verdict(replans.worse == 0),
        ],
    ]


def print_summary(rows: list[list[object]], title: str, load_start: tuple[float, ...]) -> None:
    print()
    print(table(["metric", "measured", "target", "verdict"], rows, title=title))
    load_end = os.getloadavg()
    print(
        f"total bench wall time {time.perf_counter() - _T_PROCESS:.0f} s; load avg at start "
        f"{load_start[0]:.2f}, at end {load_end[0]:.2f} (other processes may share the 2 cores)"
    )


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=100, help="random start poses (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ap.add_argument(
        "--peer-starts", type=int, default=10, help="starts solved by the SLSQP peer (default 10)"
    )
    ap.add_argument("--infeasible", type=int, default=20, help="infeasible requests (default 20)")
    ap.add_argument(
        "--warm-starts", type=int, default=6, help="starts of the warm-replan section (default 6)"
    )
    ap.add_argument(
        "--warm-rounds", type=int, default=3, help="rounds of the warm-replan section (default 3)"
    )
    ap.add_argument("--warm-only", action="store_true", help="run only section 6, the warm replans")
    ap.add_argument(
        "--gap-starts", type=int, default=30, help="starts of the exact-area gap (default 30)"
    )
    ap.add_argument(
        "--gap-only", action="store_true", help="run only section 7, the exact-area gap"
    )
    ap.add_argument(
        "--bend-starts", type=int, default=40, help="starts of the bend section (default 40)"
    )
    ap.add_argument(
        "--bend-only", action="store_true", help="run only section 8, roadways with bends"
    )
    return ap.parse_args()


def main() -> int:
    args = parse_args()
    load_start = os.getloadavg()
    if args.gap_only:
        return gap_only(args)
    if args.bend_only:
        return bend_only(args)
    if args.warm_only:
        return warm_only(args)
    build = measure_build()  # 1, before anything else
    print_header(args, load_start)
    print_build(build)
    rng = np.random.default_rng(args.seed)
    lat = section_latency(args, rng)  # 2
    inf = section_infeasible(args, rng)  # 3
    peers = section_peers(args, lat)  # 4
    base = section_baselines(lat)  # 5
    replans = section_warm_replans(args, lat)  # 6
    rows = summary_rows(args, build, lat, inf, peers, base, replans)
    print()
    from bench.exact_gap import gap_section

    rows += gap_section(args.gap_starts, args.seed, table)  # 7
    rows += section_bends(args)  # 8
    print_summary(rows, f"Summary (N = {N_STEPS})", load_start)
    return 0


def gap_only(args: argparse.Namespace) -> int:
    """Section 7 alone (``--gap-only``)."""
    from bench.exact_gap import gap_section

    load_start = os.getloadavg()
    print(f"Planner benchmark, section 7 only; code: {code_state('planner')}")
    print(f"args: --gap-starts {args.gap_starts} --seed {args.seed}; load avg {load_start[0]:.2f}")
    print()
    rows = gap_section(args.gap_starts, args.seed, table)
    print_summary(rows, "Summary, section 7", load_start)
    return 0


def section_bends(args: argparse.Namespace) -> list[list[object]]:
    """Section 8: plan latency on a roadway with bends against a straight one (bench/bends.py);
    returns its summary row."""
    res = bends.run(args.bend_starts, args.seed)
    print(
        table(
            bends.HEADERS,
            bends.rows(res),
            title=(
                f"8. Roadways with bends: {args.bend_starts} road-frame starts (chainage 0-20 m, "
                "|d| <= 1.2 m, |heading| <= 6 deg), straight and bend interleaved"
            ),
        )
    )
    print()
    ratio = bends.p95_ratio(res)
    target = bends.BEND_P95_RATIO_TARGET
    cpu = bends.cpu_p95_ratio(res)
    return [
        ["plan p95 bend / straight", f"{ratio:.2f}", f"<= {target}", verdict(ratio <= target)],
        ["plan CPU p95 bend / straight", f"{cpu:.2f}", f"<= {target}", verdict(cpu <= target)],
    ]


def bend_only(args: argparse.Namespace) -> int:
    """Section 8 alone (``--bend-only``)."""
    load_start = os.getloadavg()
    print(f"Planner benchmark, section 8 only; code: {code_state('planner')}")
    print(f"args: --bend-starts {args.bend_starts} --seed {args.seed}; load {load_start[0]:.2f}")
    print()
    print_summary(section_bends(args), "Summary, section 8", load_start)
    return 0


def warm_only(args: argparse.Namespace) -> int:
    """Section 6 alone (``--warm-only``): its starts are the first ``--warm-starts`` feasible
    ones of section 2's draw (the same seed gives the same starts as the full run)."""
    from planner.model.errors import PlanInfeasible, SolverFailed
    from planner.planning.search import plan, warm_up
    from tests.common import ROADWAY, request_in_road_frame

    load_start = os.getloadavg()
    print(f"Planner benchmark, section 6 only; code: {code_state('planner')}")
    print(
        f"args: --starts {args.starts} --warm-starts {args.warm_starts} --warm-rounds "
        f"{args.warm_rounds} --seed {args.seed}; load {load_start[0]:.2f}"
    )
    print()
    warm_up(N_STEPS)
    rng = np.random.default_rng(args.seed)
    starts = [
        (float(rng.uniform(-5.0, 5.0)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-12, 12)))
        for _ in range(args.starts)
    ]  # as section 2 draws them
    plans = []
    for s, d, h in starts:
        try:
            plans.append(plan(request_in_road_frame(s, d, h, roadway=ROADWAY)))
        except (PlanInfeasible, SolverFailed):
            plans.append(None)
    replans = section_warm_replans(args, Latency(starts, [], plans, {}))  # reads starts, plans
    print_summary(warm_summary(replans), "Summary, section 6", load_start)
    return 0


def _kinds(k: dict[str, int]) -> str:
    rest = {n: c for n, c in k.items() if n != "PlanInfeasible" and c}
    return ", ".join(f"{n} {c}" for n, c in rest.items()) or "-"


if __name__ == "__main__":
    sys.exit(main())
