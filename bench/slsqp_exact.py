"""The fair SLSQP peer: the planner's own main NLP in single shooting, with exact derivatives.

``bench/plan_bench.py``'s numpy peer hands SLSQP finite differences while IPOPT gets CasADi's
exact derivatives, so its time ratio measures automatic differentiation as much as the solver.
Here the compiled NLP's own oracle (``CorrectionNLP._solver.oracle()``: objective and
constraints of the multiple-shooting NLP) is called with the poses rolled out from the controls
by the NLP's arc step (``nlp.ca_arc``), which makes it the same single-shooting problem as the
numpy peer, and CasADi differentiates it: one compiled Function gives the objective, its
gradient, the constraints and their Jacobian. The dynamics rows vanish identically and are
dropped; the terminal tolerances, bounds on the last pose in the multiple-shooting NLP, become
two constraint rows.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np


class ExactSLSQPPeer:
    """SLSQP with CasADi's exact gradient and Jacobian on the ``main`` NLP of ``nlp``."""

    def __init__(self, nlp: Any, params: np.ndarray, bounds: Any) -> None:
        from planner.planning.nlp import PARAM_NAMES, ca_arc

        n = self.n = nlp.steps
        v, om = ca.SX.sym("v", n), ca.SX.sym("om", n)
        p = ca.SX.sym("p", len(PARAM_NAMES))
        s, d, th = ca.SX(0.0), p[0], p[1]
        S, D, T = [], [], []
        for k in range(n):  # the NLP's own arc step: the poses as functions of the controls
            s, d, th = ca_arc(s, d, th, v[k], om[k])
            S.append(s)
            D.append(d)
            T.append(th)
        x = ca.vertcat(v, om, *S, *D, *T)
        f, g = nlp._solver.oracle()(x, p)
        _, dyn_end = nlp._rows["dynamics"]
        lbx, ubx, lbg, ubg = nlp._bounds(bounds)
        rows = ca.vertcat(g[dyn_end:], D[-1], T[-1])
        lo = np.concatenate([lbg[dyn_end:], [lbx[4 * n - 1], lbx[5 * n - 1]]])
        hi = np.concatenate([ubg[dyn_end:], [ubx[4 * n - 1], ubx[5 * n - 1]]])
        w = ca.vertcat(v, om)
        self._fun = ca.Function(
            "shooting", [w, p], [f, ca.gradient(f, w), rows, ca.jacobian(rows, w)]
        )
        self.params = params
        self.eq_rows = np.flatnonzero(lo == hi)
        self.lo_rows = np.flatnonzero(np.isfinite(lo) & (lo != hi))
        self.hi_rows = np.flatnonzero(np.isfinite(hi) & (lo != hi))
        self.lo, self.hi = lo, hi
        self.bounds = list(zip(lbx[: 2 * n], ubx[: 2 * n], strict=True))
        self._x: bytes | None = None
        self._out: tuple[np.ndarray, ...] = ()
        self.n_evals = 0

    def _eval(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        key = x.tobytes()
        if key != self._x:  # scipy asks for f, grad, g and jac separately at the same point
            self.n_evals += 1
            self._out = tuple(np.asarray(o) for o in self._fun(x, self.params))
            self._x = key
        return self._out

    def objective(self, x: np.ndarray) -> float:
        return float(self._eval(x)[0].ravel()[0])

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self._eval(x)[1].ravel()

    def solve(self, guess_v: np.ndarray, guess_omega: np.ndarray) -> dict[str, object]:
        from scipy.optimize import minimize

        lo_x = np.array([b[0] for b in self.bounds])
        hi_x = np.array([b[1] for b in self.bounds])
        x0 = np.clip(np.concatenate([guess_v, guess_omega]), lo_x, hi_x)
        lo, hi, lr, hr, er = self.lo, self.hi, self.lo_rows, self.hi_rows, self.eq_rows

        def ineq(x: np.ndarray) -> np.ndarray:
            g = self._eval(x)[2].ravel()
            return np.concatenate([g[lr] - lo[lr], hi[hr] - g[hr]])

        def ineq_jac(x: np.ndarray) -> np.ndarray:
            jac = self._eval(x)[3]
            return np.vstack([jac[lr], -jac[hr]])

        cons: list[dict[str, Any]] = [{"type": "ineq", "fun": ineq, "jac": ineq_jac}]
        if er.size:
            cons.append(
                {
                    "type": "eq",
                    "fun": lambda x: self._eval(x)[2].ravel()[er] - lo[er],
                    "jac": lambda x: self._eval(x)[3][er],
                }
            )
        self.n_evals = 0
        self._x = None
        t0, c0 = time.perf_counter(), time.process_time()
        res = minimize(
            self.objective,
            x0,
            jac=self.gradient,
            method="SLSQP",
            bounds=self.bounds,
            constraints=cons,
            options={"maxiter": 300, "ftol": 1e-8},
        )
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        g = self._eval(res.x)[2].ravel()
        viol = max(
            float(np.max(np.maximum(lo - g, 0.0), initial=0.0)),
            float(np.max(np.maximum(g - hi, 0.0), initial=0.0)),
            float(np.max(np.maximum(lo_x - res.x, 0.0))),
            float(np.max(np.maximum(res.x - hi_x, 0.0))),
        )
        return {
            "x": res.x,
            "success": bool(res.success),
            "message": str(res.message),
            "nit": int(res.nit),
            "time_s": elapsed,
            "cpu_s": cpu,
            "objective": self.objective(res.x),
            "violation": viol,
            "evals": self.n_evals,
        }
