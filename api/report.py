"""What ``roadheader compare`` writes: the table (CSV, JSON), the figures (PNG, SVG) and a
self-contained HTML report.

The figures, one colour per variant throughout:

(a) ``paths``: one panel per planned variant in the roadway frame (``s`` along the centre line,
    ``d`` left of it, equal axes): the corridor, the region the body sweeps, its derived part
    (outside the corridor and the start footprint) in red, the paths of P, of the head H and of
    the rear R (the paper's figure 3);
(b) ``wheel_speeds``: the planned left and right drive-wheel speeds per step [rpm], one panel per
    variant, the follow-on steps shaded;
(c) ``pose_errors``: the true along, lateral and heading errors against the reference per step,
    in the first seed's closed-loop run of every variant, with the convergence band.

The Agg backend is selected before pyplot is imported, so this module works without a display.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import textwrap
from collections.abc import Sequence
from datetime import UTC, datetime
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

from api.compare import TABLE_COLUMNS, Outcome, Scenario, TableRow, yes_no
from planner.model.plan import Plan
from planner.model.units import FloatArray
from planner.model.vehicle import body_points, subposes
from planner.planning.geometry import footprints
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


def colour(index: int) -> str:
    """The colour of the variant at ``index`` (the same in every figure and in the report)."""
    return _COLOURS[index % len(_COLOURS)]


def _wrap(text: str, width: int = 48) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


# --- (a) the paths over the corridor -----------------------------------------------------------


def _to_road(plan: Plan, geom: Any) -> Any:
    road = plan.request.roadway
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


def derived_region(plan: Plan) -> Any:
    """The plan's swept region minus the corridor and the start footprint (mine frame)."""
    road = plan.request.roadway
    start = np.array(plan.request.start.as_tuple())
    x0, y0, x1, y1 = plan.swept_region.bounds
    s = road.to_road(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))[:, 0]
    corridor = road.corridor(float(s.min()) - 1.0, float(s.max()) + 1.0)
    excavated = shapely.union(corridor, footprints(start[None, :], plan.request.vehicle)[0])
    return shapely.difference(plan.swept_region, excavated)


def _panel_path(ax: Axes, plan: Plan, name: str, index: int) -> None:
    road = plan.request.roadway
    hw = road.half_width_m
    ax.axhspan(-hw, hw, color="0.93", zorder=0)
    ax.axhline(hw, color="0.45", lw=0.8)
    ax.axhline(-hw, color="0.45", lw=0.8)
    ax.axhline(0.0, color="k", ls="-.", lw=0.8)
    c = colour(index)
    _fill(ax, _to_road(plan, plan.swept_region), facecolor=c, alpha=0.22, edgecolor=c, lw=0.6)
    _fill(ax, _to_road(plan, derived_region(plan)), facecolor=DERIVED_COLOUR, edgecolor="none")
    start = np.array(plan.request.start.as_tuple())
    _fill(
        ax,
        _to_road(plan, footprints(start[None, :], plan.request.vehicle)[0]),
        facecolor="none",
        edgecolor="k",
        lw=0.8,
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
    ax.set_title(
        f"{name}: {m.transition_steps} steps, derived {m.derived_area_m2:.2f} m² "
        f"(left {m.overcut_left_m2:.2f}, right {m.overcut_right_m2:.2f})",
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
        _panel_path(ax, o.plan, o.variant.name, i)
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
    fig.legend(handles=handles, loc="outside lower center", ncol=8, fontsize=8, frameon=False)
    missing = [o.variant.name for o in outcomes if o.plan is None]
    title = "(a) paths and excavation, roadway frame: d > 0 left of the line's direction"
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


# --- files -------------------------------------------------------------------------------------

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


def _csv_value(key: str, value: Any) -> Any:
    if value is None:
        return ""
    if key == "error":
        return f"{str(value.get('type', '')).rsplit('/', 1)[-1]}: {value.get('detail', '')}"
    return value


def write_table(rows: Sequence[TableRow], out_dir: Path, meta: dict[str, Any]) -> None:
    """``table.csv`` (one line per variant, ``TABLE_COLUMNS``) and ``table.json`` (``meta`` and
    the rows, null where a value does not exist)."""
    with (out_dir / "table.csv").open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(TABLE_COLUMNS)
        for r in rows:
            data = r.as_json()
            writer.writerow([_csv_value(k, data[k]) for k in TABLE_COLUMNS])
    doc = {**meta, "columns": list(TABLE_COLUMNS), "rows": [r.as_json() for r in rows]}
    text = json.dumps(doc, indent=2, allow_nan=False)
    (out_dir / "table.json").write_text(text + "\n", encoding="utf-8")


# --- the HTML report ---------------------------------------------------------------------------

_CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222;
       max-width: 1150px; margin: 2em auto; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; margin-top: 1.6em; }
.meta { color: #555; font-size: 0.92em; } .meta code { font-size: 0.95em; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; font-size: 0.82em; margin: 0.6em 0; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.35em; text-align: right; vertical-align: top; }
th { background: #eee; font-weight: 600; } td.name, th.name { text-align: left; min-width: 9em; }
tr.error td { background: #fff3f3; } td.detail { text-align: left; max-width: 40em; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; margin-right: 0.4em;
          vertical-align: -0.1em; border: 1px solid #555; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #444; }
pre { background: #f6f6f6; border: 1px solid #ddd; padding: 0.6em; font-size: 0.85em;
      white-space: pre-wrap; }
dl dt { font-weight: 600; } dl dd { margin: 0 0 0.4em 1.2em; }
@media print {
  @page { size: A4 landscape; margin: 12mm; }
  body { max-width: none; margin: 0; font-size: 10pt; }
  figure, table, pre { break-inside: avoid; }
  figure img { max-height: 170mm; width: auto; }
  h2 { break-after: avoid; }
  tr.error td { background: none; }
}
"""


def _fmt(x: float | int | None, digits: int) -> str:
    if x is None:
        return "–"
    return str(x) if isinstance(x, int) else f"{x:.{digits}f}"


def _table_html(outcomes: Sequence[Outcome]) -> str:
    head = (
        "<tr><th class='name' rowspan='2'>variant</th><th rowspan='2'>planner</th>"
        "<th rowspan='2'>transition steps</th><th rowspan='2'>head crosses the line</th>"
        "<th colspan='4'>excavation [m²]</th>"
        "<th colspan='2'>wheel speeds [rpm]</th><th colspan='5'>closed loop over the seeds</th>"
        "</tr><tr><th>swept</th><th>derived</th><th>left overcut</th><th>right overcut</th>"
        "<th>max change between steps</th><th>mean |left − right|</th><th>converged runs</th>"
        "<th>converged step mean / worst</th><th>residual lateral mean [m]</th>"
        "<th>residual lateral worst [m]</th><th>derived, driven, mean [m²]</th></tr>"
    )
    body = []
    for i, o in enumerate(outcomes):
        r = o.table
        name = f"<span class='swatch' style='background:{colour(i)}'></span>{html.escape(r.name)}"
        if r.seeds:
            worst = "never" if r.converged_step_worst is None else str(r.converged_step_worst)
            conv = f"{r.converged_runs}/{r.seeds}"
            step = f"{_fmt(r.converged_step_mean, 1)} / {worst}"
        else:
            conv = step = "–"
        cells = [
            r.planner,
            _fmt(r.transition_steps, 0),
            yes_no(r.head_crossed_centre_line).replace("-", "–"),
            _fmt(r.swept_area_m2, 2),
            _fmt(r.derived_area_m2, 3),
            _fmt(r.overcut_left_m2, 3),
            _fmt(r.overcut_right_m2, 3),
            _fmt(r.max_wheel_speed_change_rpm, 4),
            _fmt(r.mean_track_speed_difference_rpm, 4),
            conv,
            step,
            _fmt(r.residual_lateral_mean_m, 3),
            _fmt(r.residual_lateral_worst_m, 3),
            _fmt(r.derived_area_closed_loop_mean_m2, 3),
        ]
        tds = "".join(f"<td>{html.escape(c)}</td>" for c in cells)
        cls = " class='error'" if r.error is not None else ""
        body.append(f"<tr{cls}><td class='name'>{name}</td>{tds}</tr>")
        if r.error is not None:
            kind = str(r.error.get("type", "")).rsplit("/", 1)[-1]
            detail = html.escape(f"no plan ({kind}): {r.error.get('detail', '')}")
            body.append(f"<tr{cls}><td></td><td class='detail' colspan='14'>{detail}</td></tr>")
        if r.simulation_error is not None:
            detail = html.escape(f"simulation failed: {r.simulation_error}")
            body.append(f"<tr><td></td><td class='detail' colspan='14'>{detail}</td></tr>")
    return f"<div class='scroll'><table>{head}{''.join(body)}</table></div>"


def _variants_html(scenario: Scenario) -> str:
    items = []
    for v in scenario.body.variants:
        overrides = json.dumps(v.overrides(), separators=(", ", ": "))
        items.append(
            f"<dt>{html.escape(v.name)}</dt><dd>planner <code>{html.escape(v.planner)}</code>; "
            f"overrides of the base: <code>{html.escape(overrides)}</code></dd>"
        )
    return f"<dl>{''.join(items)}</dl>"


def render_html(
    scenario: Scenario,
    outcomes: Sequence[Outcome],
    pngs: dict[str, bytes],
    *,
    command: str,
    seeds: Sequence[int],
    created: datetime,
) -> str:
    """The self-contained report: table, figures (inlined PNG), variants, the scenario file."""
    sim = (
        f"{len(seeds)} closed-loop runs per variant (seeds {seeds[0]}–{seeds[-1]}): track slip "
        "drawn every step from U[0.1, 0.35], UWB noise 0.03 m and 1.5 deg, the SVD-UKF and the "
        "sliding-mode controller (docs/tracking.md)"
        if seeds
        else "not simulated (--no-sim)"
    )
    figures = "".join(
        f"<figure><img alt='{name}' src='data:image/png;base64,"
        f"{base64.b64encode(png).decode('ascii')}'><figcaption>"
        f"{html.escape(FIGURE_CAPTIONS[name])}</figcaption></figure>"
        for name, png in pngs.items()
    )
    description = f"<p>{html.escape(scenario.description)}</p>" if scenario.description else ""
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(scenario.title)} – trajectory comparison</title>
<style>{_CSS}</style></head>
<body>
<h1>{html.escape(scenario.title)}</h1>
{description}
<p class="meta">Trajectory comparison of <code>{html.escape(scenario.source)}</code>, made
{created.strftime("%Y-%m-%d %H:%M UTC")} by <code>{html.escape(command)}</code>.<br>
Simulation: {html.escape(sim)}.</p>
<h2>Comparison</h2>
{_table_html(outcomes)}
<dl class="meta">
<dt>excavation</dt><dd>areas of the whole plan (transition and follow-on), exact (shapely):
the swept region, its derived part outside the designed corridor and the start footprint, and
that part left and right of the centre line.</dd>
<dt>wheel speeds</dt><dd>of the plan under the nominal slip: the largest change of either
track's speed from one step to the next (mechanical wear), and the mean difference between the
tracks over the transition (skid steering: a proxy for track slip and drive power).</dd>
<dt>closed loop</dt><dd>the converged step is the first from which the 5-step mean of the true
lateral and heading errors against the plan's reference stays within 0.15 m and 4 deg (never:
a run did not converge); the residual lateral error is the mean offset from the centre line over
the last 5 steps of a run; the driven derived area is that of the path the machine really
drove, slip and all.</dd>
</dl>
<h2>Figures</h2>
{figures}
<h2>Variants</h2>
{_variants_html(scenario)}
<h2>Scenario file</h2>
<pre>{html.escape(scenario.text)}</pre>
</body></html>
"""


def write_report(
    out_dir: Path,
    scenario: Scenario,
    outcomes: Sequence[Outcome],
    *,
    command: str,
    seeds: Sequence[int],
    created: datetime | None = None,
) -> list[Path]:
    """Write the table, the figures and ``report.html`` to ``out_dir``; the files written."""
    created = created or datetime.now(UTC)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "title": scenario.title,
        "scenario": scenario.source,
        "created": created.isoformat(timespec="seconds"),
        "command": command,
        "seeds": list(seeds),
    }
    write_table([o.table for o in outcomes], out_dir, meta)
    pngs = write_figures(outcomes, out_dir)
    text = render_html(scenario, outcomes, pngs, command=command, seeds=seeds, created=created)
    (out_dir / "report.html").write_text(text, encoding="utf-8")
    names = ["table.csv", "table.json", *(f"{n}.{ext}" for n in pngs for ext in ("png", "svg"))]
    return [out_dir / n for n in [*names, "report.html"]]
