"""Trajectory comparison (api/compare*.py, api/report*.py, ``roadheader compare``).

The scenario parser names the line and field of what is wrong; the table's numbers equal the
planner's own metrics for every variant, planned independently; the figures and the report are
written and complete; ``POST /v1/plans/compare`` and the command give the same rows.
"""

from __future__ import annotations

import base64
import html
import json
import re
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import replace
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from api.cli import EXIT_INVALID, main
from api.compare_scenario import ScenarioError, load_scenario, parse_scenario
from api.compare_table import table_row
from api.problems import PROBLEM_BASE
from api.report import render_html
from api.schemas import CompareOut, PlanRequestModel, plan_request_to_planner
from planner.model.errors import PlanInfeasible
from planner.model.plan import Plan
from planner.planning.search import plan_with
from planner.sim.scenarios import PAPER_FILTER
from planner.sim.simulation import NOISY_BAND, SimulationConfig, run_seeds
from tests.api.conftest import raw, service

PAPER = Path(__file__).resolve().parents[2] / "examples" / "paper-trajectories.toml"
SEEDS = 2
FIGURES = ("paths", "wheel_speeds", "pose_errors")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PLAN_COLUMNS = (
    "name",
    "planner",
    "transition_steps",
    "head_crossed_centre_line",
    "swept_area_m2",
    "derived_area_m2",
    "overcut_left_m2",
    "overcut_right_m2",
    "max_wheel_speed_change_rpm",
    "mean_track_speed_difference_rpm",
    "error",
)
"""The table's columns that come from the plan alone (the service does not simulate)."""
PROBLEM_KEYS = ("type", "title", "status")


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``roadheader compare examples/paper-trajectories.toml --out DIR --seeds 2``, run once."""
    out = tmp_path_factory.mktemp("compare") / "out"
    assert main(["compare", str(PAPER), "--out", str(out), "--seeds", str(SEEDS)]) == 0
    return out


def _table(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "table.json").read_text())
    return data


# --- the scenario parser -----------------------------------------------------------------------

BASE = """\
title = "t"
[base]
start = { x_m = 0.8, y_m = 0.0, heading_deg = 95.0 }
"""


def _variants(*bodies: str) -> str:
    return BASE + "".join(f"\n[[variants]]\n{b}\n" for b in bodies)


def _line_of(text: str, needle: str, occurrence: int = 0) -> int:
    lines = [i + 1 for i, line in enumerate(text.splitlines()) if line.strip() == needle]
    return lines[occurrence]


def test_a_toml_syntax_error_names_line_and_column() -> None:
    text = BASE + "limits = { max_steps = 20\n"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "bad.toml")
    message = str(info.value)
    assert message.startswith("bad.toml: TOML syntax error")
    assert "line 4" in message and "column" in message


def test_a_bad_field_in_the_third_variant_names_its_line_and_path() -> None:
    text = _variants(
        'name = "a"',
        'name = "b"\nplanner = "arc"',
        'name = "c"\nlimits = { max_step_m = -1.0 }',
    )
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "s.toml")
    line = _line_of(text, "[[variants]]", 2)
    assert f"s.toml:{line}: variants.2.limits.max_step_m: " in str(info.value)
    assert "greater than 0" in str(info.value)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (_variants('name = "a"', 'name = "b"\nplanner = "magic"'), "variants.1.planner: "),
        (_variants('name = "a"', 'name = "a"'), "variants.1.name: duplicate variant name 'a'"),
        (_variants('name = "a"\nturbo = true'), "variants.0.turbo: "),
        (_variants('name = "a"\nroadway = { width_m = 2.0 }'), "variants.0.roadway.width_m: "),
        (_variants('name = "a"\nlimits = { max_steps = "many" }'), "variants.0.limits.max_steps"),
        (
            _variants('name = "a"\nlimits = { max_step = 20 }'),  # a typo: as the API answers it
            "variants.0.limits.max_step: Extra inputs are not permitted; did you mean 'max_steps'?",
        ),
        (_variants("planner = 'arc'"), "variants.0.name: Field required"),
        (BASE, "variants: none"),
        ('title = "t"\n[[variants]]\nname = "a"\n', "base: missing"),
        ('[base]\nstart = { x_m = 0.8 }\n[[variants]]\nname = "a"\n', "base.start.y_m: "),
        (_variants('name = "a"') + "turbo = 1\n", "variants.0.turbo"),
        ("turbo = 1\n" + _variants('name = "a"'), "unknown top-level key(s) 'turbo'"),
        ("seeds = 0\n" + _variants('name = "a"'), "seeds: must be an integer in [1, 1000]"),
    ],
)
def test_an_invalid_scenario_names_the_field(text: str, expected: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "s.toml")
    assert expected in str(info.value)


def test_a_valid_scenario_merges_each_variant_onto_the_base() -> None:
    scenario = load_scenario(PAPER)
    assert scenario.title == "The paper's two trajectories" and scenario.seeds == 20
    by_name = {v.name: v for v in scenario.variants}
    t2 = by_name["trajectory 2: head may not cross"]
    assert t2.body.limits.max_steps == 40
    assert t2.body.start.heading_deg == 95.0  # from the base
    assert not t2.request.requirements.head_may_cross_centre_line
    assert by_name["arc heuristic"].planner == "arc"
    assert by_name["arc heuristic"].body.limits.max_steps == 20


def test_the_command_exits_2_on_an_invalid_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_variants('name = "a"', 'name = "b"\nplanner = "magic"'))
    assert main(["compare", str(path), "--out", str(tmp_path / "out")]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert f"{path}:{_line_of(path.read_text(), '[[variants]]', 1)}: variants.1.planner" in err
    assert main(["compare", str(tmp_path / "missing.toml")]) == EXIT_INVALID
    assert "cannot read" in capsys.readouterr().err
    assert main(["compare", str(PAPER), "--seeds", "0"]) == EXIT_INVALID
    assert not (tmp_path / "out").exists()


# --- the table against the planner -------------------------------------------------------------


def _independent_request(base: dict[str, Any], variant: dict[str, Any]) -> PlanRequestModel:
    """A variant's request merged by hand (the paper's overrides are one level deep)."""
    body = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for key, value in variant.items():
        if key in ("name", "planner"):
            continue
        body[key] = {**body.get(key, {}), **value} if isinstance(value, dict) else value
    return PlanRequestModel.model_validate(body)


def _wheel_metrics(plan: Plan) -> tuple[float, float]:
    left = np.array([s.wheel_speeds.left_rpm for s in plan.steps])
    right = np.array([s.wheel_speeds.right_rpm for s in plan.steps])
    n = plan.metrics.transition_steps
    change = max(np.abs(np.diff(left)).max(), np.abs(np.diff(right)).max())
    return float(change), float(np.abs(left[:n] - right[:n]).mean())


def test_the_table_equals_the_planners_metrics_for_every_variant(paper_out: Path) -> None:
    data = tomllib.loads(PAPER.read_text())
    rows = _table(paper_out)["rows"]
    assert [r["name"] for r in rows] == [v["name"] for v in data["variants"]]
    assert [r["head_crossed_centre_line"] for r in rows[:2]] == [True, False]
    for variant, r in zip(data["variants"], rows, strict=True):
        # compare plans with quality "best" unless the file says otherwise (docs/cli.md)
        independent = plan_request_to_planner(_independent_request(data["base"], variant))
        request = replace(independent, quality="best")
        planner = variant.get("planner", "optimal")
        assert r["planner"] == planner
        if variant["name"] == "constant controls":
            with pytest.raises(PlanInfeasible) as info:
                plan_with(request, planner)
            assert r["error"]["type"] == PROBLEM_BASE + "plan-infeasible"
            # the diagnosis is deterministic (no clock in the planner): the very same message
            assert info.value.message.startswith("no plan meets the requirements")
            assert r["error"]["detail"] == info.value.message
            assert "requirements.constant_controls" in {
                b["requirement"] for b in r["error"]["blocking"]
            }
            assert r["transition_steps"] is None and r["seeds"] == 0
            continue
        plan = plan_with(request, planner)
        m = plan.metrics
        assert r["error"] is None
        assert r["transition_steps"] == m.transition_steps
        assert r["head_crossed_centre_line"] == m.head_crossed_centre_line
        for key in ("swept_area_m2", "derived_area_m2", "overcut_left_m2", "overcut_right_m2"):
            assert r[key] == pytest.approx(getattr(m, key), rel=1e-9, abs=1e-12), key
        change, diff = _wheel_metrics(plan)
        assert r["max_wheel_speed_change_rpm"] == pytest.approx(change, rel=1e-12)
        assert r["mean_track_speed_difference_rpm"] == pytest.approx(diff, rel=1e-12)
        assert r["seeds"] == SEEDS and 0 <= r["converged_runs"] <= SEEDS
        assert r["residual_lateral_worst_m"] >= r["residual_lateral_mean_m"] >= 0.0


def test_the_simulation_columns_equal_the_seed_runs(paper_out: Path) -> None:
    data = tomllib.loads(PAPER.read_text())
    row = _table(paper_out)["rows"][0]
    request = plan_request_to_planner(_independent_request(data["base"], data["variants"][0]))
    config = SimulationConfig(request, filter=PAPER_FILTER, band=NOISY_BAND, steps=30)
    runs = run_seeds(config, range(SEEDS))
    residuals = [r.metrics.residual_lateral_m for r in runs]
    assert row["residual_lateral_mean_m"] == pytest.approx(np.mean(residuals), rel=1e-12)
    assert row["residual_lateral_worst_m"] == pytest.approx(max(residuals), rel=1e-12)
    converged = [r.metrics.converged_step for r in runs if r.metrics.converged_step is not None]
    assert row["converged_runs"] == len(converged)
    if len(converged) == SEEDS:
        assert row["converged_step_worst"] == max(converged)


def test_the_csv_has_a_line_per_variant(paper_out: Path) -> None:
    lines = (paper_out / "table.csv").read_text().splitlines()
    assert lines[0].split(",")[:3] == ["name", "planner", "transition_steps"]
    assert len(lines) == 1 + len(_table(paper_out)["rows"])
    assert any("plan-infeasible: no plan meets the requirements" in line for line in lines)


# --- figures and the report --------------------------------------------------------------------


def test_the_figures_are_written_as_png_and_svg(paper_out: Path) -> None:
    for name in FIGURES:
        png = (paper_out / f"{name}.png").read_bytes()
        assert png.startswith(PNG_SIGNATURE) and len(png) > 20_000, name
        root = ET.parse(paper_out / f"{name}.svg").getroot()
        assert root.tag.endswith("svg"), name
        assert len(list(root.iter())) > 100, name


def test_the_report_is_self_contained_and_names_every_variant(paper_out: Path) -> None:
    text = (paper_out / "report.html").read_text()
    for variant in tomllib.loads(PAPER.read_text())["variants"]:
        assert html.escape(variant["name"]) in text
    images = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", text)
    assert len(images) == len(FIGURES)
    assert all(base64.b64decode(i).startswith(PNG_SIGNATURE) for i in images)
    assert "@media print" in text and "no plan (plan-infeasible)" in text
    assert "roadheader compare" in text and "seeds 0–1" in text
    [scenario_file] = re.findall(r"<pre>(.*?)</pre>", text, re.DOTALL)
    assert "<" not in scenario_file and html.unescape(scenario_file) == PAPER.read_text()
    assert not re.search(r"(src|href)=['\"]?https?:", text)  # nothing to fetch
    assert _unbalanced_tags(text) == []
    for section in ("Comparison", "Figures", "Variants", "Scenario file"):
        assert f"<h2>{section}</h2>" in text


VOID_ELEMENTS = {"meta", "img", "br"}


def _unbalanced_tags(text: str) -> list[str]:
    """End tags that close nothing or the wrong element, and elements left open."""

    class Tags(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.open: list[str] = []
            self.wrong: list[str] = []

        def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
            if tag not in VOID_ELEMENTS:
                self.open.append(tag)

        def handle_endtag(self, tag: str) -> None:
            if self.open and self.open[-1] == tag:
                self.open.pop()
            else:
                self.wrong.append(f"</{tag}> in {'/'.join(self.open)}")

    parser = Tags()
    parser.feed(text)
    parser.close()
    return parser.wrong + [f"<{tag}> not closed" for tag in parser.open]


def test_the_report_escapes_what_the_file_says() -> None:
    text = (
        'title = "<b>bold</b> & co"\ndescription = "a <script>alert(1)</script>"\n'
        "[base]\nstart = { x_m = 0.8, y_m = 0.0, heading_deg = 95.0 }\n"
        '[[variants]]\nname = "<i>x</i>"\n'
    )
    scenario = parse_scenario(text, "<s>.toml")
    created = datetime(2024, 1, 2, 3, 4, tzinfo=UTC)
    command = "roadheader compare '<s>.toml'"
    out = render_html(scenario, [], {}, command=command, seeds=[], created=created)
    assert "<script>" not in out and "<b>" not in out and "<i>" not in out and "<s>" not in out
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in out and "&lt;i&gt;x&lt;/i&gt;" in out
    assert "<h1>&lt;b&gt;bold&lt;/b&gt; &amp; co</h1>" in out
    assert "made\n2024-01-02 03:04 UTC" in out
    assert _unbalanced_tags(out) == []


def test_no_sim_plans_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "baselines.toml"
    path.write_text(
        _variants('name = "arc"\nplanner = "arc"', 'name = "pp"\nplanner = "pure_pursuit"')
    )
    out = tmp_path / "out"
    assert main(["compare", str(path), "--out", str(out), "--no-sim"]) == 0
    printed = capsys.readouterr().out
    assert "arc" in printed and "pure_pursuit" in printed and "derived" in printed
    table = _table(out)
    assert table["seeds"] == [] and all(r["seeds"] == 0 for r in table["rows"])
    assert not (out / "pose_errors.png").exists()
    assert "not simulated" in (out / "report.html").read_text()


# --- the service and the command agree ---------------------------------------------------------


@pytest.mark.anyio
async def test_the_service_and_the_command_give_the_same_rows(tmp_path: Path) -> None:
    data = tomllib.loads(PAPER.read_text())
    body = {"base": data["base"], "variants": data["variants"]}
    async with service(tmp_path, warm_steps=(20,)) as client:
        response = await raw(client).post("/v1/plans/compare", json=body)
    assert response.status_code == 200, response.text
    served = [table_row(r).as_json() for r in CompareOut.model_validate(response.json()).rows]
    # the service's default quality is "fast", the command's "best": compare like with like
    out = tmp_path / "fast"
    args = ["compare", str(PAPER), "--out", str(out), "--no-sim", "--quality", "fast"]
    assert main(args) == 0
    command = _table(out)["rows"]
    assert len(served) == len(command)
    for s, c in zip(served, command, strict=True):
        for key in PLAN_COLUMNS:
            if key == "error" and c[key] is not None:  # the same deterministic diagnosis
                assert s[key] is not None
                keys = (*PROBLEM_KEYS, "detail", "blocking")
                assert {k: s[key][k] for k in keys} == {k: c[key][k] for k in keys}
            elif isinstance(c[key], float):
                assert s[key] == pytest.approx(c[key], rel=1e-9), (c["name"], key)
            else:
                assert s[key] == c[key], (c["name"], key)


# --- the bend example (issue 11) ----------------------------------------------------------------

BEND = PAPER.parent / "bend.toml"


def test_the_bend_example_compares_starts_round_a_bend_with_and_without_a_zone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = load_scenario(BEND)
    names = [v.name for v in scenario.variants]
    assert len(names) == 6
    roads = {v.request.roadway.centre_line for v in scenario.variants}
    [line] = roads  # every variant on the base's roadway with bends
    assert line is not None and line.min_radius_m == 30.0
    # the starts: before, on and after the tangent point (chainage 15 m), 1.2 m left of the line
    starts = [v.request.roadway.pose_to_road(v.request.start.as_tuple()) for v in scenario.variants]
    assert [round(float(s[0])) for s in starts] == [10, 15, 20] * 2
    assert all(abs(float(s[1]) - 1.2) < 1e-3 for s in starts)
    assert [len(v.request.keep_out) for v in scenario.variants] == [0, 0, 0, 1, 1, 1]
    assert {z.name for v in scenario.variants for z in v.request.keep_out} == {"old working"}

    out = tmp_path / "bend"
    assert main(["compare", str(BEND), "--no-sim", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rows = _table(out)["rows"]
    assert [r["name"] for r in rows] == names
    zone = scenario.variants[3].request.keep_out[0].polygon
    for variant, r in zip(scenario.variants, rows, strict=True):
        if r["error"] is not None:  # a zone the planner enforces may leave a start without a plan
            assert variant.request.keep_out
            continue
        if not variant.request.keep_out:
            assert r["keep_out_clearance_m"] is None
            continue
        # null until the planner reports the clearance; its distance to the zone once it does
        plan = plan_with(replace(variant.request, quality="best"), "optimal")  # the CLI's
        if r["keep_out_clearance_m"] is not None:
            distance = plan.swept_region.distance(zone)
            assert r["keep_out_clearance_m"] == pytest.approx(distance, abs=1e-6)
    assert "keep" in printed.splitlines()[2]
    assert (out / "paths.png").read_bytes().startswith(PNG_SIGNATURE)
    assert "keep-out clearance" in (out / "report.html").read_text()
