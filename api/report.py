"""What ``roadheader compare`` writes to its output directory: the table (CSV, JSON), the figures
(PNG, SVG; ``api.report_figures``) and a self-contained HTML report.

The report is rendered from the jinja2 template ``api/templates/report.html.j2``, autoescaped:
every name, message and the scenario file's text arrive as text, never as markup. The figures
are inlined as PNG data, so the report needs nothing else to be read or printed.
"""

from __future__ import annotations

import base64
import csv
import json
from collections.abc import Sequence
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import Any

import jinja2

from api.compare import Outcome
from api.compare_scenario import Scenario
from api.compare_table import TABLE_COLUMNS, TableRow, problem_kind, yes_no
from api.report_figures import FIGURE_CAPTIONS, colour, write_figures

# --- the table ---------------------------------------------------------------------------------


def _csv_value(key: str, value: Any) -> Any:
    if value is None:
        return ""
    if key == "error":
        return f"{problem_kind(value)}: {value.get('detail', '')}"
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


@cache
def _template() -> jinja2.Template:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("api", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    return env.get_template("report.html.j2")


def _fmt(x: float | int | None, digits: int) -> str:
    if x is None:
        return "–"
    return str(x) if isinstance(x, int) else f"{x:.{digits}f}"


def _table_rows(outcomes: Sequence[Outcome]) -> list[dict[str, Any]]:
    """The report's table: per variant its colour, name, formatted cells and notes."""
    rows = []
    for i, o in enumerate(outcomes):
        r = o.table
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
            _fmt(r.keep_out_clearance_m, 3),
            conv,
            step,
            _fmt(r.residual_lateral_mean_m, 3),
            _fmt(r.residual_lateral_worst_m, 3),
            _fmt(r.derived_area_closed_loop_mean_m2, 3),
        ]
        error = None
        if r.error is not None:
            error = f"no plan ({problem_kind(r.error)}): {r.error.get('detail', '')}"
        simulation_error = None
        if r.simulation_error is not None:
            simulation_error = f"simulation failed: {r.simulation_error}"
        rows.append(
            {
                "name": r.name,
                "colour": colour(i),
                "cells": cells,
                "error": error,
                "simulation_error": simulation_error,
            }
        )
    return rows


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
    figures = [
        {
            "name": name,
            "png_base64": base64.b64encode(png).decode("ascii"),
            "caption": FIGURE_CAPTIONS[name],
        }
        for name, png in pngs.items()
    ]
    variants = [
        {
            "name": v.name,
            "planner": v.planner,
            "overrides": json.dumps(v.overrides(), separators=(", ", ": ")),
        }
        for v in scenario.body.variants
    ]
    return _template().render(
        scenario=scenario,
        created=created.strftime("%Y-%m-%d %H:%M UTC"),
        command=command,
        simulation=sim,
        rows=_table_rows(outcomes),
        figures=figures,
        variants=variants,
    )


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
