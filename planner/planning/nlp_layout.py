"""What the NLP takes and where it lies: its parameters, its per-request bounds, and the named
blocks of its decision vector x and constraint rows g.

``NLPParams`` is the parameter vector p by name (field order is vector order), ``NLPBounds`` the
limits and requirements of one request in the NLP frame, ``NLPLayout`` the slices of x and g of
one compiled solver (planner/planning/nlp.py builds it with ``BlockStack`` while it builds the
expressions), and ``Interval`` writes bounds by block, ``lo <= x[name] <= hi``, into the
``NLPBox`` of one solve (``request_box``: every limit and requirement of a request). A new
variable or constraint is one ``push`` and one bound.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType

import casadi as ca
import numpy as np

from planner.model.units import FloatArray

HEAD_MARGIN_M = 1e-3  # [m] head clearance kept from the line when it may not cross
TOL_MARGIN = 1e-6  # [m or rad] tolerances are tightened by this so re-simulation verifies them


@dataclass(frozen=True)
class NLPParams:
    """The NLP's parameters for one request, in the NLP frame; field order is vector order."""

    d0: float  # [m] start lateral offset (mirrored so the start head has d >= 0)
    th0: float  # [rad] start heading relative to the line
    front: float  # [m] a, reference point to front
    rear: float  # [m] L - a, reference point to rear
    half_width: float  # [m] W / 2 of the body
    gauge: float  # [m] track gauge B
    radius: float  # [m] drive-wheel radius r
    slip_left: float  # [1] nominal slip of the (mirrored) left track
    slip_right: float  # [1] nominal slip of the (mirrored) right track
    corridor_half_width: float  # [m]
    weight_lateral: float = 1.0  # [1] elastic: weight of the terminal lateral slack
    weight_heading: float = 1.0  # [1] elastic: weight of the terminal heading slack
    weight_head: float = 1.0  # [1] elastic: weight of the head-crossing slack
    weight_along: float = 1.0  # [1] elastic: weight of the final along-line slack
    bend: tuple[float, ...] | None = None
    """``-bend`` solvers only: the centre line's pieces and the first follow-on step's length
    (``nlp.BEND_PARAMS`` values); None on a straight roadway."""
    zones: tuple[float, ...] | None = None
    """``-zones`` solvers only: the keep-out zones' slots (``zones.ZONE_BLOCK`` values, after
    ``bend``); None without zones near the plan."""

    def vector(self, bend: bool = False, zones: bool = False) -> FloatArray:
        """The parameter vector p: ``PARAM_NAMES`` in order, then (for a ``-bend`` solver) the
        ``bend`` values, then (for a ``-zones`` solver) the ``zones`` values."""
        p = np.array([getattr(self, name) for name in PARAM_NAMES], dtype=float)
        for wanted, name, extra in ((bend, "bend", self.bend), (zones, "zones", self.zones)):
            if wanted:
                if extra is None:
                    raise ValueError(f"this solver needs NLPParams.{name}")
                p = np.concatenate([p, extra])
        return p


PARAM_NAMES = tuple(f.name for f in fields(NLPParams) if f.name not in ("bend", "zones"))
"""Order of the NLP parameter vector (a ``-bend`` solver's ``bend`` values follow it, then a
``-zones`` solver's ``zones`` values)."""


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
class Blocks:
    """Named consecutive blocks of one vector: ``vector[blocks[name]]`` is the block ``name``."""

    slices: Mapping[str, slice]
    size: int

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]


class BlockStack:
    """Builds a CasADi column block by block, remembering where each block lies."""

    def __init__(self) -> None:
        self._parts: list[ca.SX] = []
        self._slices: dict[str, slice] = {}
        self._size = 0

    def push(self, name: str, block: ca.SX) -> ca.SX:
        start, self._size = self._size, self._size + int(block.numel())
        self._parts.append(block)
        self._slices[name] = slice(start, self._size)
        return block

    def column(self) -> ca.SX:
        return ca.vertcat(*self._parts)

    def blocks(self) -> Blocks:
        return Blocks(MappingProxyType(dict(self._slices)), self._size)


@dataclass(frozen=True)
class NLPLayout:
    """Where everything lies in the NLP's vectors, for one solver (steps and variant).

    ``x`` (decision variables): ``v`` [m/step], ``omega`` [rad/step], the poses after each step
    ``s`` [m], ``d`` [m], ``th`` [rad], and the elastic ``slack`` (``nlp.SLACK_NAMES``, then
    ``zones.ZONE_SLACK_NAMES`` in a ``-zones`` solver; empty in ``main``). ``g`` (constraint
    rows): ``dynamics``, ``wheels``, ``follow_on_turn``, ``turn_change``, ``constant``,
    ``head``, ``along``, elastic or on a bend ``terminal_lateral`` and ``terminal_heading``, and
    in a ``-zones`` solver ``keep_out`` (slot by slot, sub-pose by sub-pose) and
    ``keep_out_follow_on`` (one per slot). The parameters ``p`` are ``NLPParams.vector()``.
    """

    steps: int
    x: Blocks
    g: Blocks


@dataclass(frozen=True)
class NLPBox:
    """Numeric bounds of one solve: ``lbx <= x <= ubx`` and ``lbg <= g(x, p) <= ubg``."""

    lbx: FloatArray
    ubx: FloatArray
    lbg: FloatArray
    ubg: FloatArray


class Interval:
    """``lo <= vector <= hi`` by named block: ``x["v"] = lo, hi``; ``x["d", -1] = lo, hi`` bounds
    the last element of block ``d``. Blocks not set keep the bounds it was made with."""

    def __init__(self, blocks: Blocks, lo: float, hi: float) -> None:
        self.blocks = blocks
        self.lo = np.full(blocks.size, lo)
        self.hi = np.full(blocks.size, hi)

    def __setitem__(
        self, key: str | tuple[str, int], bounds: tuple[float | FloatArray, float | FloatArray]
    ) -> None:
        if isinstance(key, str):
            where: slice | int = self.blocks[key]
        else:  # one element of a block, counted from its end when negative
            rows, index = self.blocks[key[0]], key[1]
            where = (rows.start if index >= 0 else rows.stop) + index
        self.lo[where], self.hi[where] = bounds


def request_box(
    layout: NLPLayout, b: NLPBounds, *, elastic: bool, bend: bool, zone_row: float | None
) -> NLPBox:
    """The numeric bounds of one solve of the solver with ``layout``: every limit and
    requirement of ``b``. ``elastic`` and ``bend`` name the solver's variant; ``zone_row`` is
    the upper bound of its keep-out rows (``-zones`` solvers), None without zones."""
    inf, xs, gs = np.inf, layout.x, layout.g

    # --- decision variables: -inf <= x <= inf unless bounded here ----------------------------
    x = Interval(xs, -inf, inf)
    x["v"] = b.v_min, b.v_max  # v_min <= v <= v_max
    x["omega"] = -b.turn_max, b.turn_max  # -turn_max <= omega <= turn_max
    x["slack"] = 0.0, inf  # 0 <= slack (elastic)
    lat, head = b.lateral_tol - TOL_MARGIN, b.heading_tol - TOL_MARGIN
    if not elastic and not bend:  # terminal tolerances, tightened: -tol <= D_n <= tol,
        x["d", -1] = -lat, lat  # -tol <= TH_n <= tol
        x["th", -1] = -head, head

    # --- constraint rows: lo <= g <= hi -----------------------------------------------------
    g = Interval(gs, 0.0, 0.0)
    g["dynamics"] = 0.0, 0.0  # next pose = arc step of the pose before
    g["wheels"] = -b.wheel_max, b.wheel_max  # -wheel_max <= wheel speeds <= wheel_max
    g["turn_change"] = -b.turn_change_max, b.turn_change_max
    # on a bend the row models the line's turn over the first follow-on step: tightened
    change = b.turn_change_max - (TOL_MARGIN if bend else 0.0) if b.follow_on else inf
    g["follow_on_turn"] = -change, change  # -change <= om_n + TH_n <= change
    # v_k - v_0 = 0 and om_k - om_0 = 0 when the controls are constant, free otherwise
    g["constant"] = (0.0, 0.0) if b.constant_controls else (-inf, inf)
    g["head"] = -inf if b.head_may_cross else HEAD_MARGIN_M, inf  # margin <= head's d
    if zone_row is not None:  # gate * (side * d - limit) <= eps: the body out of each strip
        g["keep_out"] = -inf, zone_row
        g["keep_out_follow_on"] = -inf, 0.0
    if elastic:
        for name, tol in (("lateral", b.lateral_tol), ("heading", b.heading_tol)):
            # |D_n| - s <= tol and |TH_n| - s <= tol, as two rows each
            g[f"terminal_{name}"] = np.array([-inf, -tol]), np.array([tol, inf])
        g["along"] = np.array([b.along_min, -inf]), np.array([inf, b.along_max])
    else:
        g["along"] = b.along_min + TOL_MARGIN, b.along_max - TOL_MARGIN  # min <= S_n <= max
        if bend:  # the same tolerances on the centre line's offset and tangent
            g["terminal_lateral"] = -lat, lat
            g["terminal_heading"] = -head, head
    return NLPBox(x.lo, x.hi, g.lo, g.hi)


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
