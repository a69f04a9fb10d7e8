"""Figures of one closed-loop run, as the paper's figures 6-10 show them.

``plot_simulation(result, path)`` writes one figure of three panels (PNG, SVG or any format
matplotlib knows, by the extension of ``path``):

(a) the path of the reference point P in the mine frame, equal aspect: the initial plan, the
    reference of every step (it moves when the tracker replans), the true path, the designed
    corridor |d| <= width/2 shaded and its centre line;
(b) the commanded left and right drive-wheel speeds per step [rpm], with the drive's limit;
(c) the true pose errors against the step's reference: along and lateral [m] on the left axis,
    heading [deg] on a twin axis, with the convergence band and the converged step.

The Agg backend is selected before pyplot is imported, so this module works without a display.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # after use("Agg"): the backend must be chosen first
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backend_bases import FigureCanvasBase

from planner.model.units import FloatArray
from planner.model.vehicle import RAD_S_TO_RPM, arc_step
from planner.sim.simulation import RESIDUAL_WINDOW, SimulationResult


def _true_path(result: SimulationResult) -> FloatArray:
    """True poses at the start of every step and after the last one, shape (n+1, 3)."""
    poses = np.array([s.true_pose for s in result.steps])
    last = result.steps[-1]
    end = arc_step(last.true_pose, last.v_true_m, last.omega_true_rad)
    return np.vstack([poses, end])


def _panel_planned_and_true_path(ax: Axes, result: SimulationResult) -> None:
    """Panel (a): the plan, the step references and the true path of P, mine frame."""
    road = result.config.request.roadway
    true_path = _true_path(result)
    planned = result.plan.poses[: len(result.steps) + 1]  # the plan as far as the run went
    refs = np.array([s.reference for s in result.steps])
    measured = np.array([s.measured_pose for s in result.steps])
    s_all = road.to_road(np.vstack([true_path[:, :2], planned[:, :2], refs[:, :2]]))[:, 0]
    s_lo, s_hi = float(s_all.min()) - 1.0, float(s_all.max()) + 1.0
    corridor = np.array(road.corridor(s_lo, s_hi).exterior.coords)
    ax.fill(
        corridor[:, 0],
        corridor[:, 1],
        color="0.9",
        edgecolor="0.6",
        label=f"corridor |d| ≤ {road.half_width_m:g} m",
    )
    centre = road.to_mine(np.array([[s_lo, 0.0], [s_hi, 0.0]]))
    ax.plot(centre[:, 0], centre[:, 1], "k-.", lw=1.0, label="centre line")
    ax.plot(planned[:, 0], planned[:, 1], "--", color="tab:blue", lw=1.5, label="initial plan (P)")
    ax.plot(refs[:, 0], refs[:, 1], "o", ms=3, mfc="none", color="tab:blue", label="step reference")
    if not np.allclose(measured, np.array([s.true_pose for s in result.steps])):
        ax.plot(measured[:, 0], measured[:, 1], ".", ms=3, color="0.5", label="UWB measurement")
    ax.plot(true_path[:, 0], true_path[:, 1], "-", color="tab:red", lw=1.5, label="true path (P)")
    ax.plot(*true_path[0, :2], "s", color="tab:red", ms=5, label="true start")
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title("(a) planned and true path of P\nmine frame, equal axes [m]")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), fontsize=8, ncol=2)
    ax.grid(True, lw=0.3)


def _panel_wheels(ax: Axes, result: SimulationResult) -> None:
    req = result.config.request
    to_rpm = RAD_S_TO_RPM / req.limits.step_duration_s  # the commands are per step [rad/step]
    left = np.array([s.output.command.wheel_left_rad_per_step for s in result.steps]) * to_rpm
    right = np.array([s.output.command.wheel_right_rad_per_step for s in result.steps]) * to_rpm
    edges = np.arange(1, left.size + 2)  # step k's command is held from k to k + 1
    ax.stairs(left, edges, baseline=None, color="tab:green", lw=1.5, label="left wheel")
    ax.stairs(right, edges, baseline=None, color="tab:purple", lw=1.5, label="right wheel")
    limit = req.vehicle.max_wheel_speed_rpm
    ax.axhline(limit, color="k", ls=":", lw=1.0, label=f"drive limit {limit:g} rpm")
    replans = [s.k for s in result.steps if s.output.replanned]
    for i, k in enumerate(replans):
        ax.axvline(k, color="tab:orange", lw=0.8, ls="--", label="replan" if i == 0 else None)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("step k")
    ax.set_ylabel("wheel speed [rpm]")
    ax.set_title("(b) commanded drive-wheel speeds [rpm]")
    ax.legend(loc="lower center", fontsize=8, framealpha=0.9, ncol=4)
    ax.grid(True, lw=0.3)


def _panel_errors(ax: Axes, result: SimulationResult) -> None:
    k = np.array([s.k for s in result.steps])
    err = np.array([s.true_error for s in result.steps])
    band = result.config.band
    span = ax.axhspan(
        -band.lateral_m,
        band.lateral_m,
        color="tab:orange",
        alpha=0.15,
        label=f"lateral band ±{band.lateral_m:g} m",
    )
    lines = [
        ax.plot(k, err[:, 0], "-o", ms=2.5, color="tab:blue", label="along error [m]")[0],
        ax.plot(k, err[:, 1], "-o", ms=2.5, color="tab:red", label="lateral error [m]")[0],
    ]
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("step k (errors at the start of the step)")
    ax.set_ylabel("position error [m]")
    ax.grid(True, lw=0.3)
    tw = ax.twinx()
    head_deg = np.degrees(err[:, 2])
    lines.append(
        tw.plot(k, head_deg, "-s", ms=2.5, color="tab:green", label="heading error [deg]")[0]
    )
    band_deg = math.degrees(band.heading_rad)
    tw.axhline(band_deg, color="tab:green", ls=":", lw=1.0)
    band_line = tw.axhline(
        -band_deg, color="tab:green", ls=":", lw=1.0, label=f"heading band ±{band_deg:g} deg"
    )
    lines.append(band_line)
    tw.set_ylabel("heading error [deg]")
    # symmetric axes so that zero (and the bands) line up on both scales
    m_lim = max(float(np.abs(err[:, :2]).max()), band.lateral_m) * 1.1
    d_lim = max(float(np.abs(head_deg).max()), band_deg) * 1.1
    ax.set_ylim(-m_lim, m_lim)
    tw.set_ylim(-d_lim, d_lim)
    conv = result.metrics.converged_step
    if conv is not None:
        lines.append(ax.axvline(conv, color="k", ls="--", lw=1.0, label=f"converged, step {conv}"))
    ax.legend(
        handles=[*lines, span], loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=4, fontsize=8
    )
    ax.set_title(
        f"(c) true pose errors [m, deg]; band on the {RESIDUAL_WINDOW}-step mean of |error|"
        if conv is not None
        else "(c) true pose errors [m, deg]; not converged"
    )


def check_plot_path(path: str | Path) -> Path:
    """``path`` if a figure can be saved there (known format, existing directory), else
    ValueError: lets a caller fail before a long simulation rather than after it."""
    out = Path(path)
    formats = FigureCanvasBase.get_supported_filetypes()
    fmt = out.suffix.lstrip(".").lower()
    if fmt not in formats:
        raise ValueError(f"unknown figure format {out.suffix!r}; one of {sorted(formats)}")
    if not out.parent.is_dir():
        raise ValueError(f"no such directory: {out.parent}")
    return out


def plot_simulation(result: SimulationResult, path: str | Path) -> Path:
    """Draw ``result`` (one seed) as three panels and save it to ``path``; returns the path."""
    if not result.steps:
        raise ValueError("the run has no steps to plot")
    out = Path(path)
    fig = plt.figure(figsize=(14.0, 9.0), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(0.6, 2.0))
    try:
        _panel_planned_and_true_path(fig.add_subplot(grid[:, 0]), result)
        _panel_wheels(fig.add_subplot(grid[0, 1]), result)
        _panel_errors(fig.add_subplot(grid[1, 1]), result)
        cfg = result.config
        m = result.metrics
        fig.suptitle(
            f"closed-loop run, seed {cfg.seed}: filter {cfg.filter.kind}, "
            f"{len(result.steps)} steps of {cfg.request.limits.step_duration_s:g} s, "
            f"residual lateral {m.residual_lateral_m:.3f} m, along {m.residual_along_m:.3f} m, "
            f"{m.replans} replans"
        )
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    return out
