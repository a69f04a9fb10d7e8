"""The figures of ``roadheader compare`` (PNG and SVG), one colour per variant throughout:

(a) ``paths``: one panel per planned variant in the roadway frame (``s`` along the centre line,
    ``d`` left of it, equal axes; a roadway with bends unrolled): the corridor, the region the
    body sweeps, its derived part (outside the corridor and the start footprint,
    ``geometry.derived_region``) in red, the keep-out zones, the paths of P, of the head H and of
    the rear R (the paper's figure 3);
(b) ``wheel_speeds``: the planned left and right drive-wheel speeds per step [rpm], one panel per
    variant, the follow-on steps shaded;
(c) ``pose_errors``: the true along, lateral and heading errors against the reference per step,
    in the first seed's closed-loop run of every variant, with the convergence band.

The Agg backend is selected before pyplot is imported, so this module works without a display.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # after use("Agg"): the backend must be chosen first
import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import PathPatch, Rectangle
from matplotlib.path import Path as MplPath

from api.compare import Outcome
from planner.model.plan import Plan
from planner.model.units import FloatArray
from planner.model.vehicle import body_points, subposes
from planner.planning.geometry import derived_region, footprints
from planner.sim.simulation import NOISY_BAND

PNG_DPI = 110
"""Resolution of the PNG figures: sharp on screen and in print, < 300 kB each."""
DERIVED_COLOUR = "#d62728"
_COLOURS = (  # matplotlib's tab10 without its red, which marks the derived excavation
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
_LOCUS_SAMPLES = 4  # sub-poses per step of the head and rear loci (they are arcs, not chords)
_UNROLL_PIECE_M = 0.2  # longest straight piece of a polygon mapped into the frame of a bend [m]
ZONE_COLOUR = "#7a1f1f"
_ZONE_REACH_M = 4.0  # how far beside the corridor panel (a) shows the keep-out zones [m]


def colour(index: int) -> str:
    """The colour of the variant at ``index`` (the same in every figure and in the report)."""
    return _COLOURS[index % len(_COLOURS)]


def _wrap(text: str, width: int = 48) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


# --- (a) the paths over the corridor -----------------------------------------------------------


def _to_road(plan: Plan, geom: Any) -> Any:
    """``geom`` in the roadway frame; on a bend its straight edges are cut into short pieces
    first, since a straight edge is a curve once the roadway is unrolled."""
    road = plan.request.roadway
    if road.centre_line is not None:
        geom = shapely.segmentize(geom, _UNROLL_PIECE_M)
    return shapely.transform(geom, lambda xy: road.to_road(xy))


_MOVE, _LINE, _CLOSE = int(MplPath.MOVETO), int(MplPath.LINETO), int(MplPath.CLOSEPOLY)


def _fill(ax: Axes, geom: Any, **style: Any) -> None:
    """Fill a (multi)polygon, holes included, as one patch."""
    polygons = getattr(geom, "geoms", [geom])
    vertices: list[FloatArray] = []
    codes: list[int] = []
    for polygon in polygons:
        if polygon.is_empty or polygon.geom_type != "Polygon":
            continue
        for ring in (polygon.exterior, *polygon.interiors):
            xy = np.asarray(ring.coords)
            vertices.append(xy)
            codes += [_MOVE] + [_LINE] * (len(xy) - 2) + [_CLOSE]
    if vertices:
        ax.add_patch(PathPatch(MplPath(np.vstack(vertices), codes), **style))


def _panel_paths_and_excavation(ax: Axes, plan: Plan, name: str, index: int) -> None:
    """One variant's panel of (a): corridor, swept and derived regions, P, head and rear loci."""
    road = plan.request.roadway
    hw = road.half_width_m
    ax.axhspan(-hw, hw, color="0.93", zorder=0)
    ax.axhline(hw, color="0.45", lw=0.8)
    ax.axhline(-hw, color="0.45", lw=0.8)
    ax.axhline(0.0, color="k", ls="-.", lw=0.8)
    c = colour(index)
    start = np.array(plan.request.start.as_tuple())
    derived = derived_region(plan.swept_region, start, road, plan.request.vehicle)
    _fill(ax, _to_road(plan, plan.swept_region), facecolor=c, alpha=0.22, edgecolor=c, lw=0.6)
    _fill(ax, _to_road(plan, derived), facecolor=DERIVED_COLOUR, edgecolor="none")
    _fill(
        ax,
        _to_road(plan, footprints(start[None, :], plan.request.vehicle)[0]),
        facecolor="none",
        edgecolor="k",
        lw=0.8,
    )
    for zone in plan.request.keep_out:
        _fill(
            ax,
            _to_road(plan, zone.polygon),
            facecolor="none",
            edgecolor=ZONE_COLOUR,
            lw=1.1,
            hatch="//",
        )
    sub = subposes(start, plan.v, plan.omega, _LOCUS_SAMPLES)
    points = body_points(sub, plan.request.vehicle)
    head, rear = road.to_road(points["head"]), road.to_road(points["rear"])
    ax.plot(head[:, 0], head[:, 1], ":", color="0.15", lw=1.1)
    ax.plot(rear[:, 0], rear[:, 1], "--", color="0.35", lw=0.9)
    p = road.to_road(plan.poses[:, :2])
    n = plan.metrics.transition_steps
    ax.plot(p[: n + 1, 0], p[: n + 1, 1], "-", color=c, lw=1.6)
    ax.plot(p[n:, 0], p[n:, 1], "-", color=c, lw=1.0, alpha=0.6)
    ax.plot(p[1 : n + 1, 0], p[1 : n + 1, 1], "o", ms=2.2, color=c)
    ax.plot(*p[n], "D", ms=4.5, color=c, mec="k", mew=0.6)
    m = plan.metrics
    clearance = ""
    if m.keep_out_clearance_m is not None:
        clearance = f"; {m.keep_out_clearance_m:.2f} m clear of the keep-out zones"
    ax.set_title(
        f"{name}: {m.transition_steps} steps, derived {m.derived_area_m2:.2f} m² "
        f"(left {m.overcut_left_m2:.2f}, right {m.overcut_right_m2:.2f}){clearance}",
        loc="left",
        fontsize=9,
    )
    ax.set_aspect("equal", adjustable="box")
    ax.set_ylabel("d [m]")
    ax.grid(True, lw=0.3)


def figure_paths(outcomes: Sequence[Outcome]) -> Figure:
    """(a) one panel per planned variant: swept and derived regions, P, head and rear loci."""
    planned = [(i, o) for i, o in enumerate(outcomes) if o.plan is not None]
    if not planned:
        fig = plt.figure(figsize=(10.0, 2.0))
        fig.text(0.5, 0.5, "no variant has a plan", ha="center", va="center")
        return fig
    lo = np.full(2, math.inf)
    hi = np.full(2, -math.inf)
    for _, o in planned:
        assert o.plan is not None
        road = o.plan.request.roadway
        x0, y0, x1, y1 = _to_road(o.plan, o.plan.swept_region).bounds
        lo = np.minimum(lo, [x0, min(y0, -road.half_width_m)])
        hi = np.maximum(hi, [x1, max(y1, road.half_width_m)])
        reach = road.half_width_m + _ZONE_REACH_M  # zones beside the corridor, not far off
        for zone in o.plan.request.keep_out:
            _, z0, _, z1 = _to_road(o.plan, zone.polygon).bounds
            lo[1] = min(lo[1], max(z0, -reach))
            hi[1] = max(hi[1], min(z1, reach))
    fig, axes = plt.subplots(
        len(planned),
        1,
        figsize=(12.5, 0.8 + 1.85 * len(planned)),
        sharex=True,
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    for ax, (i, o) in zip(axes[:, 0], planned, strict=True):
        assert o.plan is not None
        _panel_paths_and_excavation(ax, o.plan, o.variant.name, i)
    axes[0, 0].set_xlim(lo[0] - 0.5, hi[0] + 0.5)
    axes[0, 0].set_ylim(lo[1] - 0.5, hi[1] + 0.5)
    axes[-1, 0].set_xlabel("s along the centre line [m]  (equal axes)")
    handles = [
        Rectangle((0, 0), 1, 1, fc="0.93", ec="0.45", lw=0.8, label="corridor"),
        Rectangle((0, 0), 1, 1, fc="0.6", alpha=0.4, label="swept region"),
        Rectangle((0, 0), 1, 1, fc=DERIVED_COLOUR, label="derived (overcut)"),
        Rectangle((0, 0), 1, 1, fc="none", ec="k", label="start footprint"),
        Line2D([], [], color="0.4", lw=1.6, marker="o", ms=2.2, label="P, transition"),
        Line2D([], [], color="0.4", marker="D", ls="none", mec="k", label="transition end"),
        Line2D([], [], color="0.15", ls=":", label="head H"),
        Line2D([], [], color="0.35", ls="--", label="rear R"),
    ]
    if any(o.plan is not None and o.plan.request.keep_out for _, o in planned):
        handles.append(
            Rectangle((0, 0), 1, 1, fc="none", ec=ZONE_COLOUR, hatch="//", label="keep-out zone")
        )
    fig.legend(handles=handles, loc="outside lower center", ncol=9, fontsize=8, frameon=False)
    missing = [o.variant.name for o in outcomes if o.plan is None]
    title = "(a) paths and excavation, roadway frame: d > 0 left of the line's direction"
    if any(o.plan is not None and o.plan.request.roadway.centre_line for _, o in planned):
        title += " (unrolled along the bends)"
    if missing:
        title += f"\nwithout a plan (not drawn): {', '.join(missing)}"
    fig.suptitle(title, fontsize=10)
    return fig


# --- (b) the wheel speeds ----------------------------------------------------------------------


def figure_wheels(outcomes: Sequence[Outcome]) -> Figure:
    """(b) the planned drive-wheel speeds per step, one panel per planned variant."""
    planned = [(i, o) for i, o in enumerate(outcomes) if o.plan is not None]
    cols = 2 if len(planned) > 1 else 1
    rows = max(1, math.ceil(len(planned) / cols))
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(11.0, 0.8 + 2.2 * rows),
        sharex=True,
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    for ax in axes.flat[len(planned) :]:
        ax.set_visible(False)
    for ax, (i, o) in zip(axes.flat, planned, strict=False):
        plan = o.plan
        assert plan is not None
        left = np.array([s.wheel_speeds.left_rpm for s in plan.steps])
        right = np.array([s.wheel_speeds.right_rpm for s in plan.steps])
        edges = np.arange(left.size + 1)  # step k is driven from k - 1 to k
        n = plan.metrics.transition_steps
        ax.axvspan(n, left.size, color="0.92", zorder=0)
        ax.stairs(left, edges, baseline=None, color=colour(i), lw=1.6, label="left")
        ax.stairs(right, edges, baseline=None, color=colour(i), lw=1.2, ls="--", label="right")
        limit = plan.request.vehicle.max_wheel_speed_rpm
        ax.axhline(limit, color="k", ls=":", lw=0.9)
        ax.set_title(_wrap(o.variant.name, 60), loc="left", fontsize=9)
        ax.legend(loc="lower right", fontsize=7, ncol=2)
        ax.grid(True, lw=0.3)
        ax.set_ylim(bottom=0.0)
    for ax in axes[-1, :]:
        ax.set_xlabel("step")
    for ax in axes[:, 0]:
        ax.set_ylabel("wheel speed [rpm]")
    fig.suptitle(
        "(b) planned drive-wheel speeds per step [rpm]; dotted: the drive's limit; "
        "shaded: follow-on steps",
        fontsize=10,
    )
    return fig


# --- (c) the pose errors in simulation ---------------------------------------------------------


def figure_errors(outcomes: Sequence[Outcome]) -> Figure | None:
    """(c) the first seed's true pose errors per step, every simulated variant; None if none."""
    simulated = [(i, o) for i, o in enumerate(outcomes) if o.runs]
    if not simulated:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(11.0, 7.5), sharex=True, layout="constrained")
    band = NOISY_BAND
    axes[1].axhspan(-band.lateral_m, band.lateral_m, color="tab:orange", alpha=0.12)
    band_deg = math.degrees(band.heading_rad)
    axes[2].axhspan(-band_deg, band_deg, color="tab:orange", alpha=0.12)
    for i, o in simulated:
        run = o.runs[0]
        k = np.array([s.k for s in run.steps])
        err = np.array([s.true_error for s in run.steps])
        style = {"color": colour(i), "lw": 1.3, "marker": "o", "ms": 2.0}
        axes[0].plot(k, err[:, 0], label=o.variant.name, **style)
        axes[1].plot(k, err[:, 1], **style)
        axes[2].plot(k, np.degrees(err[:, 2]), **style)
        conv = run.metrics.converged_step
        if conv is not None:
            for ax in axes:
                ax.axvline(conv, color=colour(i), lw=0.8, ls="--", alpha=0.7)
    for ax, label in zip(
        axes, ("along error [m]", "lateral error [m]", "heading error [deg]"), strict=True
    ):
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("step (errors at the start of the step)")
    seed = simulated[0][1].runs[0].config.seed
    fig.legend(loc="outside lower center", ncol=min(4, len(simulated)), fontsize=8, frameon=False)
    fig.suptitle(
        f"(c) true pose errors against the reference, closed loop, seed {seed}: slip U[0.1, 0.35] "
        f"and UWB noise, SVD-UKF\nshaded: the convergence band (±{band.lateral_m:g} m, "
        f"±{band_deg:g} deg, on the 5-step mean); dashed: each variant's converged step",
        fontsize=10,
    )
    return fig


# --- the files ---------------------------------------------------------------------------------

FIGURE_CAPTIONS = {
    "paths": "Paths of the reference point P, the head H and the rear R over the corridor, with "
    "the region the body sweeps and, in red, the derived excavation outside the corridor.",
    "wheel_speeds": "Planned left and right drive-wheel speeds per step: the steps' changes wear "
    "the drive, the difference between the tracks is the skid steering that slips and costs "
    "power.",
    "pose_errors": "True pose errors of the first seed's closed-loop run with track slip and UWB "
    "noise, tracked by the sliding-mode controller on the SVD-UKF estimate.",
}


def write_figures(outcomes: Sequence[Outcome], out_dir: Path) -> dict[str, bytes]:
    """Save every figure as ``NAME.png`` and ``NAME.svg`` in ``out_dir``; the PNG bytes by name."""
    made: dict[str, Figure | None] = {
        "paths": figure_paths(outcomes),
        "wheel_speeds": figure_wheels(outcomes),
        "pose_errors": figure_errors(outcomes),
    }
    pngs: dict[str, bytes] = {}
    for name, fig in made.items():
        if fig is None:  # not made this time: an earlier run's would contradict the report
            for ext in ("png", "svg"):
                (out_dir / f"{name}.{ext}").unlink(missing_ok=True)
            continue
        try:
            buffer = io.BytesIO()
            fig.savefig(buffer, format="png", dpi=PNG_DPI)
            pngs[name] = buffer.getvalue()
            (out_dir / f"{name}.png").write_bytes(pngs[name])
            fig.savefig(out_dir / f"{name}.svg", format="svg")
        finally:
            plt.close(fig)
    return pngs
