"""The smooth building blocks of the NLP (planner/planning/nlp.py): the exact arc step in CasADi,
the softplus and sigmoid of the surrogate, and the shooting point of a control guess."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from planner.model.units import FloatArray
from planner.planning.nlp_layout import NLPParams

SOFTPLUS_SHARPNESS = 20.0  # [1/m] softplus(beta*x)/beta ~ max(x, 0) with 5 cm rounding
START_EDGE_SOFTNESS_M = 0.05  # [m] width of the smooth start-footprint indicator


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


def softplus(x: ca.SX) -> ca.SX:
    """``log(1 + exp(beta x)) / beta`` ~ ``max(x, 0)``, rounded over ``1 / SOFTPLUS_SHARPNESS``."""
    beta = SOFTPLUS_SHARPNESS
    # log(1 + exp(beta x)) / beta, written to stay finite for large |x|
    return (ca.fmax(beta * x, 0.0) + ca.log1p(ca.exp(-ca.fabs(beta * x)))) / beta


def sigmoid(x: ca.SX) -> ca.SX:
    """A smooth step from 0 to 1 over about ``START_EDGE_SOFTNESS_M``."""
    return 0.5 * (1.0 + ca.tanh(x / (2.0 * START_EDGE_SOFTNESS_M)))


def shooting_poses(
    params: NLPParams, v: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The poses ``(s, d, th)`` after each step of the controls, rolled out from the start with
    the NLP's arc step: the multiple-shooting point whose dynamics rows vanish."""
    n = v.size
    gs, gd, gth = np.zeros(n), np.zeros(n), np.zeros(n)
    s, d, th = 0.0, float(params.d0), float(params.th0)
    for k in range(n):
        chord = v[k] * float(np.sinc(omega[k] / 2.0 / np.pi))
        mid = th + omega[k] / 2.0
        s, d, th = s + chord * math.cos(mid), d + chord * math.sin(mid), th + omega[k]
        gs[k], gd[k], gth[k] = s, d, th
    return gs, gd, gth


def corner_tracks(n: int, per_step: int) -> ca.Function:
    """``(x, [front, rear, half]) -> (corners, Jacobian)``: the body corners at sub-poses
    1 .. per_step * n of the controls ``x = (v, omega)`` (2n,), in the start's body frame, all
    x then all y, four a sub-pose in the order of ``vehicle.CORNERS``; and their Jacobian in
    x, dense (the warm correction's, planner/planning/warm.py ``cleared``)."""
    x = ca.SX.sym("x", 2 * n)
    body = ca.SX.sym("body", 3)
    front, rear, half = body[0], body[1], body[2]
    offsets = ((front, half), (-rear, half), (-rear, -half), (front, -half))  # vehicle.CORNERS
    s, d, th = ca.SX(0.0), ca.SX(0.0), ca.SX(0.0)
    xs: list[ca.SX] = []
    ys: list[ca.SX] = []
    for k in range(n):
        for j in range(1, per_step + 1):
            f = j / per_step
            sj, dj, tj = ca_arc(s, d, th, x[k] * f, x[n + k] * f)
            c, si = ca.cos(tj), ca.sin(tj)
            for a, b in offsets:
                xs.append(sj + a * c - b * si)
                ys.append(dj + a * si + b * c)
        s, d, th = ca_arc(s, d, th, x[k], x[n + k])
    corners = ca.vertcat(*xs, *ys)
    return ca.Function(
        f"corner_tracks_{n}", [x, body], [corners, ca.densify(ca.jacobian(corners, x))]
    )
