"""The centre line inside the NLP: a few pieces of constant curvature as solver parameters.

The NLP is posed in the tangent frame of the centre line at the start's chainage ``s0`` (origin
on the line there, x along the tangent, mirrored when the start head is right of the line), the
same frame as on a straight roadway. On a roadway with bends the corridor's lateral offset of a
point is no longer its y: it is the offset from the centre line, which near the plan is a chain
of at most ``PIECES`` pieces of constant curvature (the elements, and the straight extensions,
that the plan can reach). Each piece enters the compiled NLP as five parameters, so one solver
serves every roadway (docs/model.md, "Roadways with bends"):

    ``x0, y0, phi0``  the piece's start pose in the NLP frame [m, m, rad],
    ``kappa``         its signed curvature, left positive [1/m],
    ``sigma0``        its start chainage relative to ``s0`` [m].

For a point at ``(t, n)`` in a piece's start frame the offset from the piece's arc is, without a
division by the curvature (so a straight, kappa = 0, is the same formula),

    ``d = (2 n - kappa (t^2 + n^2)) / (1 + sqrt((kappa t)^2 + (1 - kappa n)^2))``

(the distance to the arc's centre minus its radius, rationalised) and the chainage along it
``atan2(kappa t, 1 - kappa n) / kappa`` (``t`` on a straight). A point belongs to the last piece
whose start normal it has passed (``t >= 0``): pieces join tangentially, so that is the closest
piece for every point within the corridor's reach (|d| below the smallest radius).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from planner.model.errors import InvalidGeometry
from planner.model.roadway import Roadway
from planner.model.units import FloatArray

PIECES = 4
"""Pieces of constant curvature the NLP can see: enough for a line, an arc and a line within
the plan's reach, plus one straight extension."""
PIECE_PARAMS = ("x0", "y0", "phi0", "kappa", "sigma0")
"""Order of one piece's parameters."""
_UNUSED_AHEAD_M = 1e4
"""How far past the window's end an unused piece starts [m]: no point of a plan reaches it."""
_STRAIGHT_KAPPA = 1e-12
"""Below this |kappa| [1/m] the chainage is the straight one (the arc form divides by kappa)."""


def pieces_in_window(
    roadway: Roadway, s0: float, back_m: float, ahead_m: float, mirror: bool
) -> FloatArray:
    """The centre line's pieces between chainages ``s0 - back_m`` and ``s0 + ahead_m``.

    Returns
    -------
    array, shape (PIECES, 5)
        One row of ``PIECE_PARAMS`` per piece, in the NLP frame (see the module docstring),
        unused rows past the end.

    Raises
    ------
    InvalidGeometry
        More than ``PIECES`` pieces lie within the window (elements too short for the plan).

    Examples
    --------
    A straight roadway is one straight piece through the origin:

    >>> (pieces_in_window(Roadway(), 3.0, 10.0, 20.0, False)[0].round(9) + 0.0).tolist()
    [-10.0, 0.0, 0.0, 0.0, -10.0]
    """
    lo, hi = s0 - back_m, s0 + ahead_m
    line = roadway.centre_line
    joints = [0.0]
    if line is not None:
        joints = list(np.cumsum([0.0] + [e.length_m for e in line.elements]))
    cuts = [lo] + [s for s in joints if lo < s < hi] + [hi]
    starts = np.array(cuts[:-1])
    if starts.size > PIECES:
        raise InvalidGeometry(
            "roadway.centre_line.elements",
            f"{starts.size} elements or extensions lie within the plan's reach "
            f"(chainage {lo:.1f} to {hi:.1f} m); at most {PIECES} are supported: use longer "
            "elements",
        )
    mids = (starts + np.array(cuts[1:])) / 2.0
    origin = roadway.pose_to_mine(np.array([s0, 0.0, 0.0]))
    poses = roadway.pose_to_mine(np.stack([starts, np.zeros_like(starts), 0 * starts], axis=-1))
    kappa = roadway.curvature_at(mids)
    c, s = math.cos(origin[2]), math.sin(origin[2])
    rel = poses[:, :2] - origin[:2]
    x, y = rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c
    phi = np.unwrap(poses[:, 2]) - origin[2]
    phi = phi - 2.0 * math.pi * np.round(phi[0] / (2.0 * math.pi))
    sign = -1.0 if mirror else 1.0
    out = np.zeros((PIECES, len(PIECE_PARAMS)))
    out[: starts.size] = np.stack([x, sign * y, sign * phi, sign * kappa, starts - s0], axis=-1)
    # unused pieces: straight, far ahead along the last piece's end tangent
    end = roadway.pose_to_mine(np.array([hi, 0.0, 0.0]))
    e_rel = end[:2] - origin[:2]
    e_phi = phi[-1] + float(kappa[-1]) * (hi - starts[-1])
    ex = e_rel[0] * c + e_rel[1] * s + _UNUSED_AHEAD_M * math.cos(e_phi)
    ey = -e_rel[0] * s + e_rel[1] * c + _UNUSED_AHEAD_M * math.sin(e_phi)
    out[starts.size :] = [ex, sign * ey, sign * e_phi, 0.0, hi - s0 + _UNUSED_AHEAD_M]
    return out


class CaCentreLine:
    """The pieces as CasADi expressions, for the offsets of many points of one NLP.

    Each point costs one dot product per piece (which start normal it has passed) and one
    offset formula: the active piece's parameters are selected first, so the NLP's derivatives
    see a single arc per point.

    Parameters
    ----------
    pieces : casadi.SX, shape (PIECES * 5,)
        ``pieces_in_window`` flattened row by row.
    """

    def __init__(self, pieces: ca.SX) -> None:
        rows = [ca.vertsplit(pieces[i * 5 : (i + 1) * 5]) for i in range(PIECES)]
        # per piece: x0, y0, cos phi0, sin phi0, phi0, kappa, sigma0 (computed once per NLP)
        self._pieces = [
            (x0, y0, ca.cos(phi0), ca.sin(phi0), phi0, kappa, sigma0)
            for x0, y0, phi0, kappa, sigma0 in rows
        ]

    def frame(self, x: ca.SX, y: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """Chainage relative to ``s0`` [m], lateral offset [m], tangent heading [rad] and
        curvature [1/m] of the centre line at the point ``(x, y)`` of the NLP frame."""
        active = list(self._pieces[0])
        for piece in self._pieces[1:]:
            x0, y0, c, s = piece[:4]
            passed = (x - x0) * c + (y - y0) * s >= 0.0  # beyond this piece's start normal
            active = [ca.if_else(passed, new, old) for new, old in zip(piece, active, strict=True)]
        x0, y0, c, s, phi0, kappa, sigma0 = active
        t = (x - x0) * c + (y - y0) * s
        n = -(x - x0) * s + (y - y0) * c
        root = ca.sqrt((kappa * t) ** 2 + (1.0 - kappa * n) ** 2)
        d = (2.0 * n - kappa * (t**2 + n**2)) / (1.0 + root)
        straight = ca.fabs(kappa) < _STRAIGHT_KAPPA
        safe = ca.if_else(straight, 1.0, kappa)
        along = ca.if_else(straight, t, ca.atan2(kappa * t, 1.0 - kappa * n) / safe)
        return sigma0 + along, d, phi0 + kappa * along, kappa

    def tangent_at(self, sigma: ca.SX) -> ca.SX:
        """Tangent heading of the centre line at chainage ``sigma`` (relative to ``s0``) [rad]."""
        phi0, kappa, sigma0 = self._pieces[0][4:]
        heading = phi0 + kappa * (sigma - sigma0)
        for piece in self._pieces[1:]:
            phi0, kappa, sigma0 = piece[4:]
            heading = ca.if_else(sigma >= sigma0, phi0 + kappa * (sigma - sigma0), heading)
        return heading


def ca_road_frame(x: ca.SX, y: ca.SX, pieces: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Chainage relative to ``s0``, lateral offset and tangent heading at one point (NLP frame);
    ``CaCentreLine`` does the same for many points of one NLP."""
    return CaCentreLine(pieces).frame(x, y)[:3]
