"""The plan viewer (``GET /viewer``): served in-process, and end to end in headless Chromium.

The browser tests start a real uvicorn on a loopback port the kernel chose (``--fd``), load
``/viewer?...&submit=1`` in Debian's headless Chromium (``--dump-dom`` after a virtual-time
budget; the page's fetch of ``POST /v1/plans`` holds virtual time until it answers), and check the
drawing, the step table and the metrics against the same plan fetched with httpx, formatted as the
page formats it. Screenshots are kept under ``test-artifacts/`` (or ``$ROADHEADER_TEST_ARTIFACTS``).

Without Chromium the browser tests skip, unless ``CI`` or ``ROADHEADER_REQUIRE_BROWSER`` is set
(``.ci/run`` sets it and installs Chromium): then they fail, so CI cannot pass without them.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import struct
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from decimal import ROUND_HALF_UP, Decimal
from html.parser import HTMLParser
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

import httpx
import pytest

from api.routes_viewer import ASSETS
from api.schemas import (
    LimitsModel,
    PlanRequestModel,
    RequirementsModel,
    RoadwayModel,
    VehicleModel,
    plan_request_to_planner,
)
from tests.api.conftest import (
    AWAY_ZONE,
    BEND_CENTRE_LINE,
    BEND_ROADWAY,
    PLAN_BODY,
    WORKED_START,
    raw,
    service,
)
from tests.api.live_server import uvicorn_server

ROOT = Path(__file__).resolve().parents[2]
INSTALL_HINT = (
    "install Debian's chromium package: `apt-get install -y --no-install-recommends chromium` "
    "(.ci/run does this on a clean machine)"
)
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--virtual-time-budget=15000",
)
WINDOW = (1400, 1000)
HTTP_TIMEOUT_S = 600.0  # the tests' own requests: solver builds on a loaded machine included


def _truthy(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in {"1", "true", "yes", "on"}


BROWSER_REQUIRED = _truthy("CI") or _truthy("ROADHEADER_REQUIRE_BROWSER")


# --- the page, formatted as viewer.js formats it -------------------------------------------------


def js_fixed(x: float, digits: int) -> str:
    """``fmt`` of viewer.js: ``Number.prototype.toFixed`` (ties away from zero, on the exact
    binary value, as ``Decimal(x)`` holds it), never ``-0.000``."""
    if not math.isfinite(x):
        return "—"
    s = str(Decimal(x).quantize(Decimal(1).scaleb(-digits), rounding=ROUND_HALF_UP))
    return s[1:] if re.fullmatch(r"-0(\.0*)?", s) else s


def js_string(x: float) -> str:
    """``String(x)`` of JavaScript for an ordinary float (integers without ``.0``)."""
    return str(int(x)) if x.is_integer() and abs(x) < 1e21 else repr(x)


def step_cells(step: dict[str, Any]) -> list[str]:
    """The step table's cells of one step (viewer.js ``STEP_COLUMNS``)."""
    wheels = step["wheel_speeds"]
    return [
        str(step["index"]),
        "follow-on" if step["section"] == "follow_on" else step["section"],
        js_fixed(step["v_m_per_step"], 3),
        js_fixed(step["turn_deg_per_step"], 2),
        js_fixed(step["pose"]["x_m"], 3),
        js_fixed(step["pose"]["y_m"], 3),
        js_fixed(step["pose"]["heading_deg"], 2),
        js_fixed(wheels["left_rpm"], 4),
        js_fixed(wheels["right_rpm"], 4),
    ]


METRIC_FORMATS = {  # viewer.js ``METRICS``: digits and unit
    "derived_area_m2": (3, "m²"),
    "swept_area_m2": (3, "m²"),
    "overcut_left_m2": (3, "m²"),
    "overcut_right_m2": (3, "m²"),
    "transition_steps": (0, ""),
    "max_step_m": (3, "m"),
    "final_lateral_error_m": (4, "m"),
    "final_heading_error_deg": (3, "°"),
}


# --- a small DOM of Chromium's --dump-dom output -------------------------------------------------

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "wbr"}


@dataclass
class Node:
    tag: str
    attrs: dict[str, str]
    children: list[Node | str] = field(default_factory=list)

    def iter(self) -> Iterator[Node]:
        yield self
        for child in self.children:
            if isinstance(child, Node):
                yield from child.iter()

    def find_all(self, tag: str | None = None, **attrs: str) -> list[Node]:
        return [
            n
            for n in self.iter()
            if (tag is None or n.tag == tag)
            and all(n.attrs.get(k.rstrip("_")) == v for k, v in attrs.items())
        ]

    def by_id(self, id_: str) -> Node:
        found = self.find_all(id=id_)
        assert len(found) == 1, f"expected one element #{id_}, found {len(found)}"
        return found[0]

    def text(self) -> str:
        parts = [c if isinstance(c, str) else c.text() for c in self.children]
        return re.sub(r"\s+", " ", "".join(parts)).strip()

    def classes(self) -> set[str]:
        return set(self.attrs.get("class", "").split())


class _Builder(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.root = Node("#document", {})
        self.stack = [self.root]

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        node = Node(tag, {k: v or "" for k, v in attrs})
        self.stack[-1].children.append(node)
        if tag not in VOID:
            self.stack.append(node)

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.stack[-1].children.append(Node(tag, {k: v or "" for k, v in attrs}))

    def handle_endtag(self, tag: str) -> None:
        for i in range(len(self.stack) - 1, 0, -1):
            if self.stack[i].tag == tag:
                del self.stack[i:]
                return

    def handle_data(self, data: str) -> None:
        self.stack[-1].children.append(data)


def parse_html(text: str) -> Node:
    builder = _Builder()
    builder.feed(text)
    builder.close()
    return builder.root


def path_vertices(d: str) -> list[int]:
    """The number of vertices of each subpath of an SVG path of M/L/Z commands."""
    subpaths = [s for s in re.split(r"(?=M)", d) if s.strip()]
    return [len(re.findall(r"-?\d+(?:\.\d+)?,-?\d+(?:\.\d+)?", s)) for s in subpaths]


# --- the service and the browser ----------------------------------------------------------------


@pytest.fixture(scope="module")
def chromium() -> str:
    """Chromium's executable; skips without it, or fails when a browser is required."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path is not None:
            return path
    if BROWSER_REQUIRED:
        pytest.fail(
            f"headless Chromium is required here (CI or ROADHEADER_REQUIRE_BROWSER is set) but "
            f"not installed: {INSTALL_HINT}"
        )
    pytest.skip(f"headless Chromium is not installed: {INSTALL_HINT}")


@pytest.fixture(scope="module")
def server(chromium: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real ``uvicorn api.main:app`` on a loopback port the kernel chose, ready; yields its base
    URL (tests/api/live_server.py)."""
    with uvicorn_server(tmp_path_factory.mktemp("viewer-server")) as base:
        yield base


@pytest.fixture(scope="module")
def artifacts() -> Path:
    """Where screenshots are kept (a directory that ignores its own contents in git)."""
    directory = Path(os.environ.get("ROADHEADER_TEST_ARTIFACTS", ROOT / "test-artifacts"))
    directory.mkdir(parents=True, exist_ok=True)
    ignore = directory / ".gitignore"
    if not ignore.exists():
        ignore.write_text("# test artefacts (screenshots of the viewer): never committed\n*\n")
    return directory


def run_chromium(executable: str, scratch: Path, url: str, *action: str) -> str:
    """Chromium headless on ``url`` with ``action`` (``--dump-dom`` or ``--screenshot=...``)."""
    profile = scratch / f"profile-{time.monotonic_ns()}"
    args = [executable, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *action, url]
    done = subprocess.run(args, capture_output=True, text=True, timeout=90, check=False)
    assert done.returncode == 0, f"chromium failed ({done.returncode}):\n{done.stderr[-3000:]}"
    return done.stdout


def dump_dom(executable: str, scratch: Path, url: str) -> Node:
    return parse_html(run_chromium(executable, scratch, url, "--dump-dom"))


def screenshot(executable: str, scratch: Path, url: str, path: Path) -> None:
    path.unlink(missing_ok=True)
    w, h = WINDOW
    run_chromium(executable, scratch, url, f"--screenshot={path}", f"--window-size={w},{h}")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert struct.unpack(">II", data[16:24]) == WINDOW
    assert len(data) > 20_000, "the screenshot is suspiciously small (a blank page?)"
    print(f"viewer screenshot: {path}")


def viewer_url(base: str, **params: Any) -> str:
    return f"{base}/viewer?{urlencode({**params, 'submit': 1})}"


# --- end to end in Chromium ----------------------------------------------------------------------


def test_viewer_draws_the_plan_the_api_returns(
    chromium: str, server: str, artifacts: Path, tmp_path: Path
) -> None:
    url = viewer_url(server, **WORKED_START)
    dom = dump_dom(chromium, tmp_path, url)
    # the same request to the API; the page sends the form's (default) roadway, vehicle, limits
    # and requirements explicitly, so an equal plan id also proves its defaults are the API's
    plan = (
        httpx.post(f"{server}/v1/plans", json=PLAN_BODY, timeout=HTTP_TIMEOUT_S)
        .raise_for_status()
        .json()
    )
    steps, metrics = plan["steps"], plan["metrics"]

    body = dom.find_all("body")[0]
    assert body.attrs.get("data-state") == "plan", dom.by_id("status").text()
    assert dom.by_id("problem").attrs.get("hidden") is not None

    # the drawing: the plan's id, the corridor, the swept region in and outside it, the loci
    drawing = dom.by_id("plan-svg")
    assert drawing.attrs["data-plan-id"] == plan["plan_id"]
    paths = {p.attrs["id"]: p for p in drawing.find_all("path") if "id" in p.attrs}
    for name in (
        "corridor",
        "centre-line",
        "swept-inside",
        "swept-outside",
        "swept-outline",
        "start-footprint",
        "path-transition",
        "head-locus",
        "rear-locus",
    ):
        assert name in paths, f"no path #{name} in the drawing"
        assert paths[name].attrs.get("d", "").startswith("M"), name
    geometry = plan["swept_region"]
    rings = (
        geometry["coordinates"]
        if geometry["type"] == "Polygon"
        else [r for polygon in geometry["coordinates"] for r in polygon]
    )
    for name in ("swept-inside", "swept-outside", "swept-outline"):
        assert path_vertices(paths[name].attrs["d"]) == [len(r) for r in rings], name
    assert paths["swept-outside"].attrs["mask"] == "url(#mask-outside)"
    assert paths["swept-inside"].attrs["clip-path"] == "url(#clip-corridor)"
    n_transition = metrics["transition_steps"]
    assert path_vertices(paths["path-transition"].attrs["d"]) == [n_transition + 1]
    if len(steps) > n_transition:
        follow_on = paths["path-follow-on"].attrs["d"]
        assert path_vertices(follow_on) == [len(steps) - n_transition + 1]
    for name in ("head-locus", "rear-locus"):
        assert path_vertices(paths[name].attrs["d"]) == [len(steps) + 1], name
    dots = [c for c in drawing.find_all("circle") if "step-dot" in c.classes()]
    assert [int(c.attrs["data-index"]) for c in dots] == [s["index"] for s in steps]

    # the step table: one row per step, every cell as the API's numbers formatted by the page
    rows = dom.by_id("steps-body").find_all("tr")
    assert len(rows) == len(steps)
    for row, step in zip(rows, steps, strict=True):
        assert [td.text() for td in row.find_all("td")] == step_cells(step)

    # the metrics, with units; the derived area leads
    derived = dom.by_id("metric-derived_area_m2")
    assert derived.text() == f"{js_fixed(metrics['derived_area_m2'], 3)} m²"
    assert float(derived.attrs["data-value"]) == metrics["derived_area_m2"]
    for key, (digits, unit) in METRIC_FORMATS.items():
        expected = js_fixed(float(metrics[key]), digits) + (f" {unit}" if unit else "")
        assert dom.by_id(f"metric-{key}").text() == expected, key
    crossed = "yes" if metrics["head_crossed_centre_line"] else "no"
    assert dom.by_id("metric-head_crossed_centre_line").text() == crossed
    assert dom.by_id("metric-plan_id").text() == plan["plan_id"]
    assert dom.by_id("metric-planner").text() == plan["planner"]

    screenshot(chromium, tmp_path, url, artifacts / "viewer-plan.png")


def test_viewer_shows_an_infeasible_plan_with_its_relaxations(
    chromium: str, server: str, artifacts: Path, tmp_path: Path
) -> None:
    params = {**WORKED_START, "final_along_max_m": 1.0}
    url = viewer_url(server, **params)
    dom = dump_dom(chromium, tmp_path, url)
    body = {"start": WORKED_START, "requirements": {"final_along_max_m": 1.0}}
    answer = httpx.post(f"{server}/v1/plans", json=body, timeout=HTTP_TIMEOUT_S)
    assert answer.status_code == 422
    problem = answer.json()
    assert problem["type"].endswith("/plan-infeasible")

    assert dom.find_all("body")[0].attrs.get("data-state") == "problem"
    box = dom.by_id("problem")
    assert "hidden" not in box.attrs
    assert box.attrs["data-type"] == "plan-infeasible"
    assert box.find_all("h2")[0].text() == f"{problem['title']} · HTTP 422"
    # the diagnosis is deterministic: the page lists exactly what this second request was told
    rows = {
        tr.find_all("td")[0].text(): [td.text() for td in tr.find_all("td")]
        for tr in dom.by_id("problem-blocking").find_all("tbody")[0].find_all("tr")
    }
    assert set(rows) == {b["requirement"] for b in problem["blocking"]}
    expected = next(
        b for b in problem["blocking"] if b["requirement"] == "requirements.final_along_max_m"
    )
    row = rows["requirements.final_along_max_m"]
    assert row[1] == "1 m"
    assert row[2] == f"{js_string(expected['feasible_from'])} m"
    assert row[4] == expected["message"]
    assert row[5] == f"Use {js_string(expected['feasible_from'])}"  # applies it to the form
    assert dom.by_id("steps-body").find_all("tr") == []
    # no plan drawn, but the corridor and the start, to see what was asked
    drawing = dom.by_id("plan-svg")
    assert "data-plan-id" not in drawing.attrs
    drawn = {p.attrs.get("id") for p in drawing.find_all("path")}
    assert {"corridor", "centre-line", "start-footprint"} <= drawn
    assert not drawn & {"swept-inside", "swept-outside", "path-transition"}

    screenshot(chromium, tmp_path, url, artifacts / "viewer-infeasible.png")


def test_viewer_draws_a_bend_with_its_chainage_and_a_keep_out_zone(
    chromium: str, server: str, artifacts: Path, tmp_path: Path
) -> None:
    roadway = {"centre_line": BEND_CENTRE_LINE}  # the form's width (the default) is added
    params = {
        **WORKED_START,
        "roadway_json": json.dumps(roadway),
        "keep_out_json": json.dumps([AWAY_ZONE]),
    }
    body = {"start": WORKED_START, "roadway": BEND_ROADWAY, "keep_out": [AWAY_ZONE]}
    plan = (
        httpx.post(f"{server}/v1/plans", json=body, timeout=HTTP_TIMEOUT_S)
        .raise_for_status()
        .json()
    )
    corridor = plan["corridor"]
    ticks = corridor["chainage_ticks"]
    for orientation in ("roadway", "north"):
        url = viewer_url(server, **params, orientation=orientation)
        dom = dump_dom(chromium, tmp_path, url)
        assert dom.find_all("body")[0].attrs.get("data-state") == "plan", dom.by_id("status").text()
        drawing = dom.by_id("plan-svg")
        assert drawing.attrs["data-plan-id"] == plan["plan_id"]  # the page sent this request
        paths = {p.attrs["id"]: p for p in drawing.find_all("path") if "id" in p.attrs}
        # the curved corridor: its edges and centre line through the answer's vertices
        assert path_vertices(paths["corridor-left"].attrs["d"]) == [
            len(corridor["left_edge"]["coordinates"])
        ]
        assert path_vertices(paths["corridor-right"].attrs["d"]) == [
            len(corridor["right_edge"]["coordinates"])
        ]
        assert path_vertices(paths["centre-line"].attrs["d"]) == [
            len(corridor["centre_line"]["coordinates"])
        ]
        n_edges = len(corridor["left_edge"]["coordinates"]) + len(
            corridor["right_edge"]["coordinates"]
        )
        assert path_vertices(paths["corridor"].attrs["d"]) == [n_edges]
        # the chainage every 5 m, labelled
        group = drawing.by_id("chainage-ticks")
        labels = [t for t in group.find_all("text") if "chainage-label" in t.classes()]
        assert [t.text() for t in labels] == [f"{js_fixed(t['chainage_m'], 0)} m" for t in ticks]
        marks = [p for p in group.find_all("path") if "chainage-tick" in p.classes()]
        assert [float(p.attrs["data-chainage"]) for p in marks] == [t["chainage_m"] for t in ticks]
        # the zone, named, and the swept region (unrolled along the bend: more vertices)
        zone = paths["keep-out-0"]
        assert zone.find_all("title")[0].text() == "keep-out zone 0: old working"
        names = [t.text() for t in drawing.find_all("text") if "keep-out-name" in t.classes()]
        assert names == ["old working"]
        rings = plan["swept_region"]["coordinates"]
        if plan["swept_region"]["type"] == "MultiPolygon":
            rings = [r for polygon in rings for r in polygon]
        drawn = path_vertices(paths["swept-outline"].attrs["d"])
        if orientation == "north":
            assert drawn == [len(r) for r in rings]
            assert path_vertices(zone.attrs["d"]) == [5]
        else:
            assert len(drawn) == len(rings) and all(
                a > b for a, b in zip(drawn, map(len, rings), strict=True)
            )
        assert "roadway with bends" in dom.by_id("request-summary").text()
        assert "keep out of old working" in dom.by_id("request-summary").text()
        clearance = plan["metrics"]["keep_out_clearance_m"]
        shown = dom.by_id("metric-keep_out_clearance_m").text()
        assert shown == ("not reported" if clearance is None else f"{js_fixed(clearance, 3)} m")
        caption = dom.by_id("drawing-caption").text()
        assert ("unrolled" in caption) == (orientation == "roadway")
        screenshot(chromium, tmp_path, url, artifacts / f"viewer-bend-{orientation}.png")


def test_viewer_marks_invalid_fields(chromium: str, server: str, tmp_path: Path) -> None:
    dom = dump_dom(chromium, tmp_path, viewer_url(server, **{**WORKED_START, "x_m": 1e7}))
    answer = httpx.post(
        f"{server}/v1/plans", json={"start": {**WORKED_START, "x_m": 1e7}}, timeout=HTTP_TIMEOUT_S
    )
    assert answer.status_code == 422
    errors = answer.json()["errors"]

    assert dom.by_id("problem").attrs["data-type"] == "invalid-input"
    items = [li.text() for li in dom.by_id("problem-errors").find_all("li")]
    assert items == [f"{e['field']}: {e['message']}" for e in errors]
    assert dom.by_id("x_m").attrs.get("aria-invalid") == "true"
    assert dom.by_id("x_m-error").text() == errors[0]["message"]


def test_viewer_marks_the_json_box_of_a_bad_element(
    chromium: str, server: str, tmp_path: Path
) -> None:
    tight = json.loads(json.dumps(BEND_CENTRE_LINE))
    tight["elements"][1]["radius_m"] = 12.0
    params = {**WORKED_START, "roadway_json": json.dumps({"centre_line": tight})}
    dom = dump_dom(chromium, tmp_path, viewer_url(server, **params))
    assert dom.by_id("problem").attrs["data-type"] == "invalid-input"
    [item] = [li.text() for li in dom.by_id("problem-errors").find_all("li")]
    assert item.startswith("roadway.centre_line.elements.1.radius_m: must be at least")
    assert dom.by_id("roadway_json").attrs.get("aria-invalid") == "true"
    # a roadway with bends and no plan: the start and the zones only, in the mine frame
    params = {
        **WORKED_START,
        "roadway_json": json.dumps({"centre_line": BEND_CENTRE_LINE}),
        "keep_out_json": json.dumps([AWAY_ZONE]),
        "final_along_max_m": 1.0,
    }
    # the same kind of request first, so that the page's finds its solvers built (the
    # diagnosis's probes of a bend with zones are a minute of builds on a loaded machine)
    warm = {
        "start": WORKED_START,
        "roadway": {"centre_line": BEND_CENTRE_LINE},
        "keep_out": [AWAY_ZONE],
        "requirements": {"final_along_max_m": 1.0},
    }
    assert httpx.post(f"{server}/v1/plans", json=warm, timeout=HTTP_TIMEOUT_S).status_code == 422
    dom = dump_dom(chromium, tmp_path, viewer_url(server, **params))
    assert dom.by_id("problem").attrs["data-type"] == "plan-infeasible"
    drawing = dom.by_id("plan-svg")
    drawn = {p.attrs.get("id") for p in drawing.find_all("path")}
    assert {"start-footprint", "keep-out-0"} <= drawn and "corridor" not in drawn
    assert dom.by_id("drawing-caption").text() == "Start, mine frame (north up, east right)"


# --- in-process ----------------------------------------------------------------------------------


def _input_value(page: Node, id_: str) -> str:
    return page.by_id(id_).attrs.get("value", "")


@pytest.mark.anyio
async def test_get_viewer_serves_the_page_open_under_an_api_key(tmp_path: Path) -> None:
    async with service(tmp_path, warm_steps=(), api_key="k3y") as client:
        http = raw(client)
        response = await http.get("/viewer")
        assert response.status_code == 200
        assert response.headers["content-type"] == "text/html; charset=utf-8"
        assert "script-src 'self'" in response.headers["content-security-policy"]
        page = parse_html(response.text)
        form = page.by_id("plan-form")
        names = {i.attrs.get("name") for i in form.find_all("input")}
        assert {"x_m", "y_m", "heading_deg", "max_steps", "api_key"} <= names
        assert {"head_may_cross_centre_line", "constant_controls"} <= names
        assert {"final_along_min_m", "final_along_max_m"} <= names
        for inp in form.find_all("input") + form.find_all("textarea"):  # each has a label
            assert page.find_all("label", for_=inp.attrs["id"]), inp.attrs["id"]
        assert {t.attrs["name"] for t in form.find_all("textarea")} == {
            "roadway_json",
            "keep_out_json",
        }
        # the placeholders are valid requests' roadway and zones
        roadway = json.loads(page.by_id("roadway_json").attrs["placeholder"])
        zones = json.loads(page.by_id("keep_out_json").attrs["placeholder"])
        plan_request_to_planner(
            PlanRequestModel.model_validate(
                {"start": WORKED_START, "roadway": roadway, "keep_out": zones}
            )
        )
        assert page.by_id("plan-svg").attrs["role"] == "img"

        # the form's defaults are the API's
        roadway, vehicle = RoadwayModel(), VehicleModel()
        requirements, limits = RequirementsModel(), LimitsModel()
        defaults = {
            "roadway_x_m": roadway.point.x_m,
            "roadway_y_m": roadway.point.y_m,
            "roadway_heading_deg": roadway.heading_deg,
            "roadway_width_m": roadway.width_m,
            "vehicle_length_m": vehicle.length_m,
            "vehicle_width_m": vehicle.width_m,
            "vehicle_reference_from_front_m": vehicle.reference_from_front_m,
            "terminal_lateral_tol_m": requirements.terminal_lateral_tol_m,
            "terminal_heading_tol_deg": requirements.terminal_heading_tol_deg,
            "max_steps": limits.max_steps,
        }
        for id_, value in defaults.items():
            assert float(_input_value(page, id_)) == pytest.approx(value), id_
        checked = {
            "head_may_cross_centre_line": requirements.head_may_cross_centre_line,
            "constant_controls": requirements.constant_controls,
        }
        for id_, value in checked.items():
            assert ("checked" in page.by_id(id_).attrs) == value, id_

        # its script and style, same origin, no third-party code
        for name, media_type in ASSETS.items():
            if name == "index.html":
                continue
            asset = await http.get(f"/viewer/{name}")
            assert asset.status_code == 200
            assert asset.headers["content-type"] == media_type
            assert "http://" not in asset.text.replace("http://www.w3.org/2000/svg", "")
            assert "https://" not in asset.text
        script = (await http.get("/viewer/viewer.js")).text
        assert 'headers["X-API-Key"]' in script
        assert "fetch(`v1/plans?planner=" in script

        # the page is open; the API it calls still needs the key
        assert (await http.post("/v1/plans", json=PLAN_BODY)).status_code == 401
        assert (await http.get("/viewer/")).status_code in (307, 308)
