"""The roadheader CLI: the plan table, the JSON shape of POST /v1/plans, and clear errors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from api.cli import EXIT_INFEASIBLE, EXIT_INVALID, EXIT_OUT_OF_TIME, main
from api.cli.plan import run_plan
from api.schemas import PlanOut, PlanRequestModel, plan_id_for
from tests.api.conftest import AWAY_ZONE, BEND_ROADWAY, WIRE_METRIC_KEYS, WORKED_START
from tests.common import PLAN_STEP_KEYS


def test_plan_json_has_the_contract_shape(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--start", "0.8,0.0,95", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"plan_id", "steps", "metrics", "swept_region", "solver"} <= set(data)
    assert set(data["steps"][0]) == PLAN_STEP_KEYS
    assert set(data["metrics"]) == WIRE_METRIC_KEYS
    assert set(data["steps"][0]["wheel_speeds"]) == {
        "left_rad_s",
        "right_rad_s",
        "left_rpm",
        "right_rpm",
    }
    assert data["swept_region"]["type"] in {"Polygon", "MultiPolygon"}
    assert {"status", "iterations", "solve_time_ms", "candidates"} <= set(data["solver"])
    PlanOut.model_validate(data)
    # units at the edge: degrees, and rpm = rad/s * 60 / (2 pi)
    ws = data["steps"][0]["wheel_speeds"]
    assert math.isclose(ws["left_rpm"], ws["left_rad_s"] * 60 / (2 * math.pi), rel_tol=1e-12)
    transition = [s for s in data["steps"] if s["section"] == "transition"]
    assert len(transition) == data["metrics"]["transition_steps"]
    assert all(abs(s["turn_deg_per_step"]) <= 3.0 + 1e-6 for s in data["steps"])
    last = transition[-1]["pose"]
    assert abs(last["x_m"] - 2.0) <= 0.01 + 1e-6  # on the line x = 2
    assert abs(last["heading_deg"] - 90.0) <= 0.2 + 1e-6


def test_plan_table_is_readable(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--start", "1.5,0.0,88"]) == 0
    out = capsys.readouterr().out
    assert "derived area" in out and "transition steps" in out and "wL [rpm]" in out


def test_config_is_the_request_body_and_start_overrides(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "req.json"
    cfg.write_text(
        json.dumps(
            {
                "start": {"x_m": 9, "y_m": 0, "heading_deg": 0},
                "limits": {"max_steps": 20},
                "follow_on_steps": 2,
            }
        )
    )
    assert main(["plan", "--config", str(cfg), "--start", "1.5,0,88", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert sum(s["section"] == "follow_on" for s in data["steps"]) == 2
    assert data["metrics"]["transition_steps"] <= 20


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--start", "0.8,0,nan"], "start.heading_deg"),
        (["--start", "0.8,0"], "--start"),
        (["--start", "a,b,c"], "--start"),
    ],
)
def test_invalid_input_names_the_field(
    args: list[str], field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", *args]) == EXIT_INVALID
    assert field in capsys.readouterr().err


def test_invalid_config_names_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "req.json"
    cfg.write_text(json.dumps({"vehicle": {"width_m": -1.0}}))
    assert main(["plan", "--start", "0.8,0,95", "--config", str(cfg)]) == EXIT_INVALID
    assert "vehicle.width_m" in capsys.readouterr().err
    cfg.write_text('{"roadway": {"width_m": 2.0}}')  # narrower than the 2.8 m machine
    assert main(["plan", "--start", "0.8,0,95", "--config", str(cfg)]) == EXIT_INVALID
    assert "roadway.width_m" in capsys.readouterr().err
    cfg.write_text("{not json")
    assert main(["plan", "--start", "0.8,0,95", "--config", str(cfg)]) == EXIT_INVALID
    assert "line 1" in capsys.readouterr().err
    cfg.write_text('{"limits": {"max_step": 15}}')  # a typo of max_steps: as the API answers it
    assert main(["plan", "--start", "0.8,0,95", "--config", str(cfg)]) == EXIT_INVALID
    assert "limits.max_step: Extra inputs are not permitted; did you mean 'max_steps'?" in (
        capsys.readouterr().err
    )


def test_infeasible_plan_exits_3_and_names_the_requirement(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "req.json"
    cfg.write_text(json.dumps({"requirements": {"constant_controls": True}}))
    assert main(["plan", "--start", "0.8,0,95", "--config", str(cfg)]) == EXIT_INFEASIBLE
    assert "per-step controls" in capsys.readouterr().err


# --- roadways with bends and keep-out zones -----------------------------------------------------

ROADWAY_TOML = """\
width_m = 5.0

[centre_line]
start = { x_m = 2.0, y_m = -10.0 }
heading_deg = 90.0
elements = [
    { kind = "line", length_m = 15.0 },
    { kind = "arc", length_m = 15.707963267948966, radius_m = 30.0, direction = "right" },
    { kind = "line", length_m = 40.0 },
]
"""


def _feature_collection(*zones: dict[str, Any]) -> dict[str, Any]:
    features = [
        {"type": "Feature", "properties": {"name": z["name"]}, "geometry": z["polygon"]}
        for z in zones
    ]
    return {"type": "FeatureCollection", "features": features}


def test_plan_takes_a_roadway_with_bends_and_keep_out_zones_from_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    roadway = tmp_path / "roadway.toml"
    roadway.write_text(ROADWAY_TOML)
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(_feature_collection(AWAY_ZONE)))
    argv = ["plan", "--start", "0.8,0,95", "--roadway", str(roadway), "--keep-out", str(zones)]
    assert main([*argv, "--quality", "fast", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    # the very plan POST /v1/plans gives that body (the same plan id: the same request)
    body = PlanRequestModel.model_validate(
        {"start": WORKED_START, "roadway": BEND_ROADWAY, "keep_out": [AWAY_ZONE]}
    )
    assert data["plan_id"] == plan_id_for(body, "optimal")
    assert data == json.loads(run_plan(body, "optimal").model_dump_json()) | {
        "solver": data["solver"]
    }
    assert len(data["corridor"]["left_edge"]["coordinates"]) > 2
    # the same from a request file holding both (TOML), and from JSON zone lists
    request = tmp_path / "request.toml"
    request.write_text(
        'start = { x_m = 0.8, y_m = 0.0, heading_deg = 95.0 }\nquality = "fast"\n\n'
        + ROADWAY_TOML.replace("width_m", "[roadway]\nwidth_m", 1).replace(
            "[centre_line]", "[roadway.centre_line]"
        )
    )
    listed = tmp_path / "zones.json"
    listed.write_text(json.dumps([AWAY_ZONE]))
    assert main(["plan", "--config", str(request), "--keep-out", str(listed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["plan_id"] == data["plan_id"]
    assert main(["plan", "--config", str(request), "--keep-out", str(listed)]) == 0
    table = capsys.readouterr().out
    reported = data["metrics"]["keep_out_clearance_m"] is not None  # once the planner reports it
    assert ("keep-out clearance" in table) == reported


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("roadway.toml", ROADWAY_TOML.replace("30.0,", "12.0,"), "elements.1.radius_m"),
        ("roadway.toml", ROADWAY_TOML.replace('"arc"', '"spiral"'), "centre_line.elements.1"),
        ("roadway.toml", "width_m = ", "TOML syntax error"),
        ("roadway.json", "[1, 2]", "must hold a roadway object"),
        ("zones.json", '{"zones": []}', "must hold a list of zones"),
        ("zones.json", json.dumps([AWAY_ZONE, AWAY_ZONE]), "keep_out.1.name"),
    ],
)
def test_bad_roadway_and_zone_files_name_the_field(
    name: str, text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / name
    path.write_text(text)
    option = "--roadway" if name.startswith("roadway") else "--keep-out"
    assert main(["plan", "--start", "0.8,0,95", option, str(path)]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1 and err.startswith("roadheader: ")


# --- --time-budget-s ----------------------------------------------------------------------------


def _answer(text: str) -> Any:
    """A plan's JSON without its timings (measurements of the run, not part of the answer)."""

    def strip(node: Any) -> Any:
        if isinstance(node, dict):
            return {
                k: strip(v) for k, v in node.items() if k not in ("solve_time_ms", "refine_time_ms")
            }
        if isinstance(node, list):
            return [strip(v) for v in node]
        return node

    return strip(json.loads(text))


def test_a_budget_that_is_met_gives_the_same_plan_as_none(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["plan", "--start", "0.8,0,95", "--json"]) == 0
    unbounded = capsys.readouterr().out
    assert main(["plan", "--start", "0.8,0,95", "--json", "--time-budget-s", "120"]) == 0
    assert _answer(capsys.readouterr().out) == _answer(unbounded)


INFEASIBLE_CONFIG = {"requirements": {"constant_controls": True}}
PAPER = Path(__file__).resolve().parents[2] / "examples" / "paper-trajectories.toml"


@pytest.mark.parametrize("config", [{}, INFEASIBLE_CONFIG], ids=["feasible", "infeasible"])
def test_a_budget_that_runs_out_exits_5_and_says_how_to_give_more_time(
    config: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A microsecond is shorter than any plan (the solvers are built before the clock starts):
    the outcome is out of time, never a plan and never infeasible (3) or solver failure (4)."""
    cfg = tmp_path / "req.json"
    cfg.write_text(json.dumps(config))
    argv = ["plan", "--start", "0.8,0,95", "--config", str(cfg), "--time-budget-s", "1e-6"]
    assert main(argv) == EXIT_OUT_OF_TIME == 5
    captured = capsys.readouterr()
    assert captured.out == ""
    [line] = captured.err.splitlines()
    assert line.startswith("roadheader: out of time: the plan did not finish within the 1e-06 s")
    assert "larger --time-budget-s" in line and "leave --time-budget-s out" in line


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--scenario", "traj1-noisy-svdukf", "--seeds", "50", "--json"],
        ["tune", "--seeds", "5", "--trials", "10"],
        ["compare", str(PAPER), "--no-sim"],
    ],
    ids=lambda argv: argv[0],
)
def test_every_long_command_takes_a_budget_and_exits_5_when_it_runs_out(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    extra = ["--out", str(tmp_path / "out")] if argv[0] == "compare" else []
    assert main([*argv, *extra, "--time-budget-s", "0.01"]) == EXIT_OUT_OF_TIME
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "out of time" in captured.err and "--time-budget-s" in captured.err
    assert not (tmp_path / "out" / "report.html").exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_budget_must_be_a_positive_number_of_seconds(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", "--start", "0.8,0,95", f"--time-budget-s={value}"]) == EXIT_INVALID
    assert "--time-budget-s" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["plan", "simulate", "tune", "compare"])
def test_the_help_lists_the_budget_and_its_exit_code(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    assert "--time-budget-s SECONDS" in text
    for code in ("0 success", "2 invalid input", "5 out of time"):  # the rest: test_cli_help
        assert code in text
