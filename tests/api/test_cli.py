"""The roadheader CLI: the plan table, the JSON shape of POST /v1/plans, and clear errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from api.cli import EXIT_INFEASIBLE, EXIT_INVALID, main
from api.schemas import PlanOut
from tests.common import PLAN_METRIC_KEYS, PLAN_STEP_KEYS


def test_plan_json_has_the_contract_shape(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--start", "0.8,0.0,95", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"plan_id", "steps", "metrics", "swept_region", "solver"} <= set(data)
    assert set(data["steps"][0]) == PLAN_STEP_KEYS
    assert set(data["metrics"]) == PLAN_METRIC_KEYS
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


def test_infeasible_plan_exits_3_and_names_the_requirement(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "req.json"
    cfg.write_text(json.dumps({"requirements": {"constant_controls": True}}))
    assert main(["plan", "--start", "0.8,0,95", "--config", str(cfg)]) == EXIT_INFEASIBLE
    assert "per-step controls" in capsys.readouterr().err
