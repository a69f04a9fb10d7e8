"""``roadheader simulate`` and ``roadheader tune``: the JSON contract, the summary against an
independent recomputation, reproducible seeds, the plot files, and clear errors."""

from __future__ import annotations

import io
import json
import math
import re
import statistics
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest

from api.cli import EXIT_INVALID, main
from planner.sim.scenarios import SCENARIOS
from planner.sim.simulation import RUN_METRICS

RUN_KEYS = {
    "seed",
    "converged_step",
    "residual_lateral_m",
    "residual_along_m",
    "residual_heading_deg",
    "mean_step_m",
    "rms_lateral_m",
    "derived_area_m2",
    "replans",
}
NOISY = ["simulate", "--scenario", "traj1-noisy-svdukf", "--steps", "12"]


def _no_nan(token: str) -> float:
    raise AssertionError(f"not strict JSON: {token}")


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _json(argv: list[str]) -> dict[str, Any]:
    code, out, _ = _run(argv)
    assert code == 0
    data: dict[str, Any] = json.loads(out, parse_constant=_no_nan)  # stdout holds JSON only
    return data


@pytest.fixture(scope="module")
def noisy() -> dict[str, Any]:
    """Three noisy seeds (they differ from each other, unlike the clean scenario's)."""
    return _json([*NOISY, "--seeds", "3", "--json"])


def test_json_has_exactly_the_contract_keys(noisy: dict[str, Any]) -> None:
    assert set(noisy) == {"scenario", "runs", "summary"}
    assert noisy["scenario"] == "traj1-noisy-svdukf"
    assert [r["seed"] for r in noisy["runs"]] == [0, 1, 2]
    for run in noisy["runs"]:
        assert set(run) == RUN_KEYS
        c = run["converged_step"]
        assert c is None or (type(c) is int and 1 <= c <= 12)
        assert type(run["replans"]) is int and run["replans"] >= 0
        for key in RUN_KEYS - {"converged_step", "seed", "replans"}:
            assert isinstance(run[key], float) and math.isfinite(run[key]), key
    assert set(RUN_METRICS) <= set(noisy["summary"])
    assert {"converged_share", "wheel_speed_max_change_rpm", "filter_repairs"} <= set(
        noisy["summary"]
    )
    for stat in noisy["summary"].values():
        assert set(stat) == {"mean", "std", "worst", "count"}


def test_summary_is_the_statistics_of_the_runs(noisy: dict[str, Any]) -> None:
    runs = noisy["runs"]
    assert len({r["residual_lateral_m"] for r in runs}) == len(runs)  # the seeds really differ
    for name in RUN_METRICS:
        values = [float(r[name]) for r in runs if r[name] is not None]
        stat = noisy["summary"][name]
        assert stat["count"] == len(values), name
        if not values:
            assert stat["mean"] is None and stat["worst"] is None
            continue
        worst = min(values) if name == "mean_step_m" else max(values)
        assert stat["mean"] == pytest.approx(statistics.fmean(values), rel=1e-12, abs=1e-15)
        assert stat["std"] == pytest.approx(statistics.pstdev(values), rel=1e-9, abs=1e-12)
        assert stat["worst"] == worst, name
    share = noisy["summary"]["converged_share"]
    converged = sum(r["converged_step"] is not None for r in runs)
    assert share["mean"] == pytest.approx(converged / len(runs))


def test_a_seed_gives_the_same_run_alone_and_in_a_batch(noisy: dict[str, Any]) -> None:
    again = [_json([*NOISY, "--seeds", "1", "--first-seed", "1", "--json"]) for _ in range(2)]
    assert again[0]["runs"] == again[1]["runs"] == [noisy["runs"][1]]


def test_never_converged_is_null_in_runs_and_summary() -> None:
    data = _json(
        ["simulate", "--scenario", "traj1-clean", "--steps", "3", "--seeds", "2", "--json"]
    )
    assert [r["converged_step"] for r in data["runs"]] == [None, None]  # too short to converge
    assert data["summary"]["converged_step"] == {
        "mean": None,
        "std": None,
        "worst": None,
        "count": 0,
    }
    assert data["summary"]["converged_share"]["mean"] == 0.0


def test_summary_table_names_every_metric() -> None:
    code, out, _ = _run(["simulate", "--scenario", "traj1-clean", "--steps", "6", "--seeds", "2"])
    assert code == 0
    for name in (*RUN_METRICS, "wheel_speed_max_change_rpm", "filter_repairs"):
        assert re.search(rf"^{name}\s", out, re.MULTILINE), name
    assert "converged share" in out and "mean" in out and "worst" in out


@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_plot_writes_the_figure(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    argv = ["simulate", "--scenario", "traj1-clean", "--steps", "8", "--seeds", "1"]
    code, out, err = _run([*argv, "--plot", str(path), "--json"])
    assert code == 0
    json.loads(out)  # the plot's message goes to stderr, not into the JSON
    assert str(path) in err
    data = path.read_bytes()
    assert path.stat().st_size > 10_000
    if suffix == ".png":
        assert data.startswith(b"\x89PNG\r\n\x1a\n")
    else:
        assert b"<svg" in data[:2000]


@pytest.mark.parametrize("name", ["run.xyz", "missing/run.png"])
def test_a_bad_plot_path_fails_before_simulating(tmp_path: Path, name: str) -> None:
    code, out, err = _run(["simulate", "--scenario", "traj1-clean", "--plot", str(tmp_path / name)])
    assert code == EXIT_INVALID
    assert out == "" and "--plot" in err


def test_plots_module_needs_no_display() -> None:
    import matplotlib

    import api.plots  # noqa: F401

    assert matplotlib.get_backend().lower() == "agg"


def test_unknown_scenario_exits_2_naming_the_valid_ones() -> None:
    code, out, err = _run(["simulate", "--scenario", "traj9", "--json"])
    assert code == EXIT_INVALID
    assert out == ""
    assert "traj9" in err
    assert all(name in err for name in SCENARIOS)


@pytest.mark.parametrize(
    "extra", [["--steps", "0"], ["--seeds", "0"], ["--first-seed", "-1"]], ids=str
)
def test_bad_numbers_exit_2(extra: list[str]) -> None:
    code, _, err = _run(["simulate", "--scenario", "traj1-clean", *extra])
    assert code == EXIT_INVALID
    assert extra[0] in err


def _score(out: str, which: str) -> float:
    match = re.search(rf"^{which} score\s+([0-9.]+|inf) m", out, re.MULTILINE)
    assert match, out
    return float(match.group(1))


def test_tune_prints_a_table_and_never_loses_to_the_default() -> None:
    argv = ["tune", "--scenario", "traj1-noisy-svdukf", "--seeds", "2", "--trials", "3"]
    code, out, _ = _run([*argv, "--seed", "7"])
    assert code == 0
    assert "k1" in out and "k_lat" in out and "score [m]" in out
    ranked = re.findall(r"^\s+\d+\s+\d+\s+0\.\d{3}\s", out, re.MULTILINE)
    assert len(ranked) == 3  # top five of three candidates
    assert re.search(r"^dflt\s+0\s", out, re.MULTILINE)
    best, default = _score(out, "best"), _score(out, "default")
    assert math.isfinite(default)
    assert best <= default  # the default gains are a candidate
    assert "best gains" in out and "--seed 7" in out
