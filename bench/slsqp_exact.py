"""The fair SLSQP peer: the planner's own main NLP in single shooting, with exact derivatives.

``bench/plan_bench.py``'s numpy peer hands SLSQP finite differences while IPOPT gets CasADi's
exact derivatives, so its time ratio measures automatic differentiation as much as the solver.
Here the compiled NLP's own oracle (``CorrectionNLP.oracle``: objective and constraints of the
multiple-shooting NLP) is called with the poses rolled out from the controls by the NLP's arc
step (``nlp_terms.ca_arc``), which makes it the same single-shooting problem as the numpy peer, and
CasADi differentiates it: one compiled Function gives the objective, its gradient, the
constraints and their Jacobian. The dynamics rows vanish identically and are dropped; the
terminal tolerances, bounds on the last pose in the multiple-shooting NLP (``NLPLayout`` blocks
``d`` and ``th``), become two constraint rows.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from bench._common import slsqp


class ExactSLSQPPeer:
    """SLSQP with CasADi's exact gradient and Jacobian on the ``main`` NLP of ``nlp``."""

    def __init__(self, nlp: Any, params: Any, bounds: Any) -> None:
        from planner.planning.nlp_layout import PARAM_NAMES
        from planner.planning.nlp_terms import ca_arc

        n = self.n = nlp.steps
        xs, gs = nlp.layout.x, nlp.layout.g
        v, om = ca.SX.sym("v", n), ca.SX.sym("om", n)
        p = ca.SX.sym("p", len(PARAM_NAMES))
        par = dict(zip(PARAM_NAMES, ca.vertsplit(p), strict=True))
        s, d, th = ca.SX(0.0), par["d0"], par["th0"]
        S, D, T = [], [], []
        for k in range(n):  # the NLP's own arc step: the poses as functions of the controls
            s, d, th = ca_arc(s, d, th, v[k], om[k])
            S.append(s)
            D.append(d)
            T.append(th)
        x = ca.SX.zeros(xs.size)
        x[xs["v"]], x[xs["omega"]] = v, om
        x[xs["s"]], x[xs["d"]], x[xs["th"]] = ca.vertcat(*S), ca.vertcat(*D), ca.vertcat(*T)
        f, g = nlp.oracle(x, p)
        dyn = gs["dynamics"]
        kept = [i for i in range(gs.size) if not dyn.start <= i < dyn.stop]
        box = nlp.box(bounds)
        last_d, last_th = xs["d"].stop - 1, xs["th"].stop - 1
        rows = ca.vertcat(g[kept], D[-1], T[-1])
        lo = np.concatenate([box.lbg[kept], [box.lbx[last_d], box.lbx[last_th]]])
        hi = np.concatenate([box.ubg[kept], [box.ubx[last_d], box.ubx[last_th]]])
        w = ca.vertcat(v, om)
        self._fun = ca.Function(
            "shooting", [w, p], [f, ca.gradient(f, w), rows, ca.jacobian(rows, w)]
        )
        self.params = params.vector()
        self.eq_rows = np.flatnonzero(lo == hi)
        self.lo_rows = np.flatnonzero(np.isfinite(lo) & (lo != hi))
        self.hi_rows = np.flatnonzero(np.isfinite(hi) & (lo != hi))
        self.lo, self.hi = lo, hi
        lo_x = np.concatenate([box.lbx[xs["v"]], box.lbx[xs["omega"]]])
        hi_x = np.concatenate([box.ubx[xs["v"]], box.ubx[xs["omega"]]])
        self.bounds = list(zip(lo_x, hi_x, strict=True))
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

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of the constraints and the bounds on (v, omega) at ``x``."""
        lo_x = np.array([b[0] for b in self.bounds])
        hi_x = np.array([b[1] for b in self.bounds])
        g = self._eval(x)[2].ravel()
        return max(
            float(np.max(np.maximum(self.lo - g, 0.0), initial=0.0)),
            float(np.max(np.maximum(g - self.hi, 0.0), initial=0.0)),
            float(np.max(np.maximum(lo_x - x, 0.0))),
            float(np.max(np.maximum(x - hi_x, 0.0))),
        )

    def solve(self, guess_v: np.ndarray, guess_omega: np.ndarray) -> dict[str, object]:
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
        out = slsqp(self.objective, x0, self.bounds, cons, self.violation, jac=self.gradient)
        out["evals"] = self.n_evals
        return out
