"""Keep-out zones inside the NLP: each zone as a lateral limit over a chainage interval.

The exact requirement (the swept region does not intersect any zone) is checked with shapely
(``candidates.violations``); the NLP only has to steer clear. In the NLP frame (chainage ``s``
from the start, offset ``d`` mirrored like the rest, planner/planning/nlp.py) a zone is replaced
by the strip that holds it,

    s_lo <= s <= s_hi  and  side * d >= limit,

``side`` the side of the centre line the zone lies on (+1 left, -1 right) and ``limit`` the
offset of its edge nearest the line; the body passes it on the line's side. The strip holds the
zone, so keeping the body out of the strip keeps it out of the zone (conservative: docs/model.md,
"Keep-out zones", measures what it costs). The body's side edge facing the zone is a segment, so
within the strip's chainage interval its largest ``side * d`` lies where the interval clips it:
at ``t_lo`` and ``t_hi``, the points of the edge at the interval's two ends (clamped to the
edge's ends, the corners). On a straight roadway ``d`` is affine along the edge and those two
points are exact; on a bend it is not (the edge is a chord of the curved frame) and the midpoint
is checked too, the limit tightened by the sagitta it can miss. The rows, at every sub-pose,

    gate(s_pt) * (side * d_pt - limit) <= ROW_EPS_M,

multiply by a smooth indicator of the interval so that points outside it are free. The interval
is widened by the sub-step motion and the body's short edges (``expand_m``). The follow-on steps
drive along the centre line after the transition: their band ``along_n - rear .. along_n +
follow-on length + front`` must not overlap the interval of a zone within their lateral reach.

Each request maps its zones near the plan (``zone_model``) to ``ZONE_SLOTS`` slots of
``ZONE_PARAMS`` solver parameters; unused slots lie far ahead and their rows are identically
zero. More zones than slots are merged pairwise, same side, nearest intervals first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import shapely

from planner.model.errors import InvalidGeometry
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray
from planner.planning.bend_frame import CaCentreLine

ZONE_SLOTS = 4
"""Zones (or merged groups of zones) one zone solver sees."""
ZONE_PARAMS = ("lo", "hi", "s_lo", "s_hi", "side", "limit", "follow_on", "weight")
"""One slot's parameters: the gate's interval (the zone's widened by ``expand_m``) [m], the
zone's own chainage interval [m], its side [+-1], its edge's offset ``side * d`` [m] (less the
margins), whether the follow-on band can reach it [0/1], and the elastic weight of its slack."""
ZONE_BLOCK = 1 + ZONE_SLOTS * len(ZONE_PARAMS)
"""Parameters of a ``-zones`` solver: the follow-on length [m], then the slots."""
ZONE_SLACK_NAMES = tuple(f"zone{i}" for i in range(ZONE_SLOTS))
"""The elastic slacks of the zone slots [m], after ``nlp.SLACK_NAMES``."""
ZONE_SLACK_SCALE_M = 0.01
"""Normalisation of a zone slack: 1 cm into a zone costs as much as 1 cm of lateral error."""

GATE_WIDTH_M = 0.05  # [m] softness of the chainage gate's sigmoids
GATE_SHIFT_M = 6.0 * GATE_WIDTH_M  # [m] the gate is 0.9975 at the interval's ends
ROW_EPS_M = 1e-3  # [m] a row may exceed 0 by this (the gate is never exactly 0 or 1)
MARGIN_M = 0.01  # [m] the NLP keeps the body this far from a zone's strip
HEADING_BOUND_RAD = math.radians(10.0)
"""Heading off the line up to which the short edges are covered by the interval's widening."""
FOLLOW_ON_PAD_M = 0.25
"""[m] widening of the follow-on band, along (the first step's heading correction, chainage
on a bend) and across (the terminal tolerances)."""
FOLD_SHARPNESS = 200.0  # [1/m] of the smooth maximum over one step's rows of a slot
SMOOTH_MAX_M = 0.1  # [m] rounding of the follow-on row's smooth max (from below)
UNUSED_S_M = 1e4  # [m] chainage of an unused slot: far beyond any plan
BEND_SEGMENT_M = 0.25  # [m] a zone's edges are sampled this finely to map them onto a bend
_ENDS_STRAIGHT = (0.0, 1.0)
_ENDS_BEND = (0.0, 0.5, 1.0)


@dataclass(frozen=True)
class ZoneSlot:
    """One slot: a zone, or zones merged, as a strip of the NLP frame."""

    zones: tuple[int, ...]
    """Indices into ``request.keep_out``."""
    s_lo: float  # [m] chainage interval relative to the start's
    s_hi: float  # [m]
    side: float  # +1: the zone lies left of the line (NLP frame, mirrored), -1: right
    limit: float  # [m] least side * d of the zone
    follow_on: bool  # whether the follow-on band can reach it laterally


@dataclass(frozen=True)
class ZoneModel:
    """A request's zones as the NLP sees them."""

    slots: tuple[ZoneSlot, ...]
    expand_m: float
    """How far the gate's interval extends past each end of a zone's [m]."""
    margin_m: float
    """How far from a zone's strip the body is kept [m]."""
    follow_on_length_m: float
    """Length of the follow-on section [m] (its steps times the straight step)."""

    @property
    def slack_names(self) -> tuple[str, ...]:
        """The elastic slack of each used slot."""
        return ZONE_SLACK_NAMES[: len(self.slots)]

    def vector(self, weights: dict[str, float] | None = None) -> FloatArray:
        """The ``ZONE_BLOCK`` parameters; ``weights`` by slack name (default 1)."""
        out = [self.follow_on_length_m]
        for i in range(ZONE_SLOTS):
            w = (weights or {}).get(ZONE_SLACK_NAMES[i], 1.0)
            if i < len(self.slots):
                z = self.slots[i]
                out += [
                    z.s_lo - self.expand_m,
                    z.s_hi + self.expand_m,
                    z.s_lo,
                    z.s_hi,
                    z.side,
                    z.limit - self.margin_m,
                    1.0 if z.follow_on else 0.0,
                    w,
                ]
            else:
                out += [UNUSED_S_M] * 4 + [1.0, 0.0, 0.0, w]
        return np.array(out, dtype=float)


def zone_model(
    request: PlanRequest, s0: float, sign: float, follow_on_step_m: float, substeps: int
) -> ZoneModel | None:
    """The zones a plan of ``request`` could touch, as slots of the NLP frame; None if none can.

    ``s0`` is the start's chainage, ``sign`` -1 when the NLP frame is mirrored, and
    ``follow_on_step_m`` the follow-on step length. A zone is near when it lies within the
    transition's reach of the start's reference point (its steps at full length plus the body's
    half diagonal) or meets the band the follow-on steps can sweep.
    """
    if not request.keep_out:
        return None
    veh, lim, req, road = request.vehicle, request.limits, request.requirements, request.roadway
    front, rear, hw = veh.reference_from_front_m, veh.rear_from_reference_m, veh.width_m / 2.0
    reach = lim.max_steps * lim.max_step_m + math.hypot(max(front, rear), hw)  # [m]
    follow_len = request.follow_on_steps * follow_on_step_m
    line = road.centre_line
    kappa = 0.0 if line is None else 1.0 / line.min_radius_m  # [1/m]
    body = max(front, rear)
    lateral_reach = (
        hw
        + req.terminal_lateral_tol_m
        + body * math.sin(req.terminal_heading_tol_rad)
        + kappa * body**2 / 2.0  # a straight body's ends off a curved line
        + FOLLOW_ON_PAD_M
    )
    ahead = lim.max_steps * lim.max_step_m + follow_len + front + hw + 1.0
    back = rear + hw + 1.0
    _, d0 = (float(c) for c in road.to_road(request.start.as_tuple()[:2]))
    depth = abs(d0) + reach
    if line is not None:
        depth = min(depth, 0.9 * line.min_radius_m)
    try:
        window: shapely.Geometry | None = road.band(s0 - back, s0 + ahead, -depth, depth)
        follow_band: shapely.Geometry | None = (
            road.band(s0 - back, s0 + ahead, -lateral_reach, lateral_reach)
            if request.follow_on_steps
            else None
        )
    except InvalidGeometry:  # the roadway comes back on itself: use the zones whole
        window = follow_band = None
    start = shapely.Point(request.start.x_m, request.start.y_m)
    slots: list[ZoneSlot] = []
    for i, zone in enumerate(request.keep_out):
        poly = zone.polygon
        near = poly.distance(start) <= reach
        if not near and (follow_band is None or not poly.intersects(follow_band)):
            continue
        part = poly if window is None else shapely.intersection(poly, window)
        if part.is_empty:
            continue
        if line is not None:
            part = shapely.segmentize(part, BEND_SEGMENT_M)
        sd = road.to_road(shapely.get_coordinates(part))
        s, d = sd[:, 0] - s0, sign * sd[:, 1]
        side = 1.0 if d.min() + d.max() >= 0.0 else -1.0
        limit = float(d.min()) if side > 0 else float(-d.max())
        follow = bool(request.follow_on_steps) and limit < lateral_reach
        slots.append(ZoneSlot((i,), float(s.min()), float(s.max()), side, limit, follow))
    if not slots:
        return None
    while len(slots) > ZONE_SLOTS:
        slots = _merge_nearest(slots)
    expand = lim.max_step_m / substeps + veh.width_m * math.sin(HEADING_BOUND_RAD)
    return ZoneModel(tuple(slots), expand, MARGIN_M, follow_len)


def _merge_nearest(slots: list[ZoneSlot]) -> list[ZoneSlot]:
    """``slots`` with the two of one side whose intervals are nearest merged into one strip."""
    best: tuple[float, int, int] | None = None
    for i, a in enumerate(slots):
        for j in range(i + 1, len(slots)):
            b = slots[j]
            if a.side != b.side:
                continue
            gap = max(a.s_lo, b.s_lo) - min(a.s_hi, b.s_hi)
            if best is None or gap < best[0]:
                best = (gap, i, j)
    assert best is not None  # more than two slots: two share a side
    _, i, j = best
    a, b = slots[i], slots[j]
    merged = ZoneSlot(
        a.zones + b.zones,
        min(a.s_lo, b.s_lo),
        max(a.s_hi, b.s_hi),
        a.side,
        min(a.limit, b.limit),
        a.follow_on or b.follow_on,
    )
    return [*slots[:i], merged, *slots[i + 1 : j], *slots[j + 1 :]]


def _smooth_max(terms: list[ca.SX]) -> ca.SX:
    """log-sum-exp of ``terms`` at ``FOLD_SHARPNESS``: at least their maximum, at most that
    plus log(len) / FOLD_SHARPNESS (written about the maximum so that exp cannot overflow)."""
    top = terms[0]
    for t in terms[1:]:
        top = ca.fmax(top, t)
    total = sum(ca.exp(FOLD_SHARPNESS * (t - top)) for t in terms)
    return top + ca.log(total) / FOLD_SHARPNESS


def _gate(x: ca.SX) -> ca.SX:
    return 0.5 * (1.0 + ca.tanh(x / (2.0 * GATE_WIDTH_M)))


class CaZones:
    """The zone slots as CasADi expressions, for the rows of one NLP.

    Parameters
    ----------
    block : casadi.SX, shape (ZONE_BLOCK,)
        ``ZoneModel.vector()`` as solver parameters.
    bend : bool
        Whether the frame is a bend's (then the edge's midpoint is checked too).
    substeps : int
        Sub-poses per step (``nlp.NLP_SUBSTEPS``), each step's rows folded into one.
    """

    def __init__(self, block: ca.SX, bend: bool, substeps: int) -> None:
        self.substeps = substeps
        self.follow_on_length = block[0]
        k = len(ZONE_PARAMS)
        self.slots = [
            dict(zip(ZONE_PARAMS, ca.vertsplit(block[1 + i * k : 1 + (i + 1) * k]), strict=True))
            for i in range(ZONE_SLOTS)
        ]
        self.fractions = _ENDS_BEND if bend else _ENDS_STRAIGHT

    def weights(self) -> list[ca.SX]:
        return [slot["weight"] for slot in self.slots]

    def step_rows(
        self,
        poses: list[tuple[ca.SX, ca.SX, ca.SX]],
        body: tuple[ca.SX, ca.SX, ca.SX],
        frame: RoadFrame,
    ) -> list[ca.SX]:
        """Each slot's row (<= ``ROW_EPS_M`` + ``self.fold_shift``) over the sub-poses of one
        step: a smooth maximum of its points' rows (``pose_rows``), from above."""
        per_pose = [self.pose_rows(pose, body, frame) for pose in poses]
        return [
            _smooth_max([r for rows in per_pose for r in rows[i]]) for i in range(len(self.slots))
        ]

    @property
    def fold_shift(self) -> float:
        """How far above its largest term a smooth maximum of equal terms lies [m]."""
        return math.log(self.substeps * len(self.fractions)) / FOLD_SHARPNESS

    def pose_rows(
        self,
        pose: tuple[ca.SX, ca.SX, ca.SX],
        body: tuple[ca.SX, ca.SX, ca.SX],
        frame: RoadFrame,
    ) -> list[list[ca.SX]]:
        """Each slot's rows at one sub-pose ``(s, d, heading)`` of the NLP frame; ``body`` is
        ``(front, rear, half width)`` [m] and ``frame(x, y)`` a point's (chainage, offset)."""
        fs, fd, th = pose
        front, rear, hw = body
        length = front + rear
        c, s = ca.cos(th), ca.sin(th)
        ends = {}  # chainage of each long edge's front and rear corner
        for e in (1.0, -1.0):
            ends[e] = (
                frame(fs + front * c - e * hw * s, fd + front * s + e * hw * c)[0],
                frame(fs - rear * c - e * hw * s, fd - rear * s + e * hw * c)[0],
            )
        rows: list[list[ca.SX]] = []
        for slot in self.slots:
            side = slot["side"]
            left, right = (1.0 + side) / 2.0, (1.0 - side) / 2.0  # side is +-1: a selection
            s_front = left * ends[1.0][0] + right * ends[-1.0][0]
            s_rear = left * ends[1.0][1] + right * ends[-1.0][1]
            span = ca.fmax(s_front - s_rear, 0.1 * length)

            def at(chainage: ca.SX, s_rear: ca.SX = s_rear, span: ca.SX = span) -> ca.SX:
                """Where along the edge (from P, [m]) it reaches ``chainage``, clamped."""
                return ca.fmin(ca.fmax(-rear + length * (chainage - s_rear) / span, -rear), front)

            t_lo, t_hi = at(slot["lo"]), at(slot["hi"])
            points = []
            for f in self.fractions:
                t = t_lo + f * (t_hi - t_lo)
                points.append(frame(fs + t * c - side * hw * s, fd + t * s + side * hw * c))
            # on a bend toward the zone the edge's offset is concave: between the samples (ends
            # and midpoint) it rises by up to kappa h^2 / 32 over a span h
            bulge: ca.SX = ca.SX(0.0)
            if len(self.fractions) > 2:
                toward = points[0][2] * side
                for point in points[1:]:
                    toward = ca.fmax(toward, point[2] * side)
                bulge = ca.fmax(toward, 0.0) * (t_hi - t_lo) ** 2 / 32.0
            out = []
            for ps, pd, _ in points:
                gate = _gate(ps - slot["lo"] + GATE_SHIFT_M) * _gate(slot["hi"] + GATE_SHIFT_M - ps)
                out.append(gate * (side * pd - slot["limit"] + bulge + self.fold_shift))
            rows.append(out)
        return rows

    def follow_on_rows(self, along_n: ca.SX, front: ca.SX, rear: ca.SX) -> list[ca.SX]:
        """Each slot's follow-on row (<= 0): the band the follow-on steps sweep, from the
        transition's end chainage ``along_n``, lies wholly before or wholly after the zone."""
        a = along_n - rear - FOLLOW_ON_PAD_M
        b = along_n + self.follow_on_length + front + FOLLOW_ON_PAD_M
        rows = []
        for slot in self.slots:
            before, after = slot["s_lo"] - b, a - slot["s_hi"]
            # max(before, after) from below, within SMOOTH_MAX_M / 2
            smooth_max = (
                before + after + ca.sqrt((before - after) ** 2 + SMOOTH_MAX_M**2) - SMOOTH_MAX_M
            ) / 2.0
            rows.append(slot["follow_on"] * (MARGIN_M - smooth_max))
        return rows


class RoadFrame:
    """``(x, y) -> (chainage, offset, curvature)`` of the NLP frame: the identity (and no
    curvature) on a straight roadway, the centre line's pieces on a bend
    (``bend_frame.CaCentreLine.frame``)."""

    def __init__(self, centre: CaCentreLine | None) -> None:
        self.centre = centre

    def __call__(self, x: ca.SX, y: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        if self.centre is None:
            return x, y, ca.SX(0.0)
        along, lateral, _, kappa = self.centre.frame(x, y)
        return along, lateral, kappa
