"""Sweeps on a Dask cluster (api/sweeps.py, ``--scheduler``, ``--workers``, the service's
``ROADHEADER_DASK_SCHEDULER``).

A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (started once for the
module, ended at its end); the results of a small gain search and comparison on them are exactly
those of the same runs in this process (the oracle: ``serial_map``, the code path of every other
test), in order; a LocalCluster of two workers gives them too; an unreachable scheduler is one
line and exit 2 (503 in the service).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from api import compare
from api.cli import EXIT_INVALID, main
from api.cli.simulate import format_trials, scenario_config
from api.compare_scenario import parse_scenario
from api.sweeps import DaskMap, sweep_map
from planner.model.errors import InvalidParameter
from planner.sim import tuning
from planner.sim.scenarios import scenario
from tests.api.conftest import raw, service

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 120.0  # [s] a scheduler and two workers on a loaded machine

TUNE_SCENARIO = "traj1-clean"
TUNE_SEEDS = [0, 1]
TUNE_TRIALS = 2
TUNE_SEED = 3

SCENARIO = """\
title = "dask sweep"
[base]
start = { x_m = 0.8, y_m = 0.0, heading_deg = 95.0 }
limits = { max_steps = 20 }
quality = "fast"

[[variants]]
name = "optimal"

[[variants]]
name = "arc"
planner = "arc"

[[variants]]
name = "constant controls"
requirements = { constant_controls = true }
"""
"""Two variants with a plan (one optimal, one baseline) and one infeasible one (its planner
error comes back from a worker as the row's error)."""
COMPARE_SEEDS = [0, 1]
SIM_SCENARIO = "traj1-noisy-svdukf"
"""A scenario with noise, so that every seed's run differs."""


# --- the cluster -------------------------------------------------------------------------------


def _start(args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "dask", *args],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group: ended with everything it started
        )


def _end(procs: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM to each process group at once, then wait (SIGKILL for one that hangs)."""
    running = [p for p in procs if p.poll() is None]
    for proc in running:
        os.killpg(proc.pid, signal.SIGTERM)
    for proc in running:
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def _address(scheduler_file: Path) -> str | None:
    """The scheduler's address once it has written its file whole."""
    try:
        return str(json.loads(scheduler_file.read_text())["address"])
    except (OSError, ValueError, KeyError):
        return None


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The address of a real ``dask scheduler`` with two single-threaded ``dask worker``s on
    127.0.0.1; the workers import this tree (``PYTHONPATH``), not an installed copy."""
    from distributed import Client

    directory = tmp_path_factory.mktemp("dask")
    address_file = directory / "scheduler.json"  # the scheduler writes its port here: no race
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADHEADER_")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    common = ["--no-dashboard", "--scheduler-file", str(address_file)]
    # its HTTP routes listen even without a dashboard: on a free port, not 8787
    args = ["scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", "127.0.0.1:0"]
    procs = [_start([*args, *common], directory / "scheduler.log", env)]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (address := _address(address_file)):
            if procs[0].poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"dask scheduler: {(directory / 'scheduler.log').read_text()[-3000:]}")
            time.sleep(0.1)
        for i in range(2):
            args = ["worker", "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1", *common]
            args += ["--local-directory", str(directory / f"w{i}")]
            procs.append(_start(args, directory / f"worker{i}.log", env))
        with Client(address, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        yield address
    finally:  # the workers first (they say goodbye to a scheduler that is still there)
        _end(procs[1:])
        _end(procs[:1])


# --- the oracles: the same runs in this process ------------------------------------------------


@pytest.fixture(scope="module")
def serial_trials() -> list[tuning.Trial]:
    config = scenario_config(TUNE_SCENARIO)
    return tuning.tune(config, TUNE_SEEDS, TUNE_TRIALS, TUNE_SEED)


@pytest.fixture(scope="module")
def serial_outcomes() -> list[compare.Outcome]:
    """``SCENARIO`` compared in this process."""
    planned = compare.plan_variants(parse_scenario(SCENARIO).variants)
    return compare.simulate_outcomes(planned, COMPARE_SEEDS)


# --- on the cluster ----------------------------------------------------------------------------


def test_the_gain_search_on_the_cluster_is_the_in_process_one(
    scheduler: str, serial_trials: list[tuning.Trial]
) -> None:
    config = scenario_config(TUNE_SCENARIO)
    seen: list[None] = []
    with sweep_map(scheduler) as map_runs:
        assert isinstance(map_runs, DaskMap)
        trials = tuning.tune(
            config, TUNE_SEEDS, TUNE_TRIALS, TUNE_SEED, lambda: seen.append(None), map_runs
        )
    assert trials == serial_trials  # every gain and score, bit for bit, in candidate order
    assert [t.index for t in trials] == list(range(TUNE_TRIALS))
    assert len(seen) == TUNE_TRIALS * len(TUNE_SEEDS)  # progress: once per run, from the futures


def test_a_planner_error_on_a_worker_is_raised_here_the_first_in_item_order(
    scheduler: str,
) -> None:
    seen: list[object] = []
    with sweep_map(scheduler) as map_runs, pytest.raises(InvalidParameter) as info:
        map_runs(scenario, ["traj1-clean", "no-such-a", "no-such-b"], seen.append)
    assert info.value.field == "scenario"  # rebuilt as the planner's own error, field and all
    assert "'no-such-a'" in info.value.message
    assert len(seen) == 1  # progress counts the runs that gave a result


def test_the_compare_command_on_the_cluster_writes_the_in_process_table(
    scheduler: str,
    serial_outcomes: list[compare.Outcome],
    tmp_path: Path,
) -> None:
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    out = tmp_path / "out"
    seeds = str(len(COMPARE_SEEDS))
    args = ["compare", str(path), "--out", str(out), "--seeds", seeds, "--scheduler", scheduler]
    assert main(args) == 0
    rows = json.loads((out / "table.json").read_text())["rows"]
    # every number of every row (the plans' and the means and worst values of their runs)
    assert rows == [json.loads(json.dumps(o.table.as_json())) for o in serial_outcomes]
    assert [r["name"] for r in rows] == ["optimal", "arc", "constant controls"]
    assert [r["seeds"] for r in rows] == [len(COMPARE_SEEDS)] * 2 + [0]
    assert rows[2]["error"]["title"] == "No plan meets the requirements"  # from a worker


@pytest.mark.anyio
async def test_the_service_plans_a_compare_on_its_cluster(
    scheduler: str, serial_outcomes: list[compare.Outcome], tmp_path: Path
) -> None:
    body = tomllib.loads(SCENARIO)
    body.pop("title")
    async with service(tmp_path, warm_steps=(), dask_scheduler=scheduler) as client:
        response = await raw(client).post("/v1/plans/compare", json=body)
    assert response.status_code == 200, response.text
    # the oracle: the rows of the same variants planned in this process
    expected = [o.row.model_dump(mode="json") for o in serial_outcomes]
    assert _timeless(response.json()["rows"]) == _timeless(expected)
    assert [r["error"] is None for r in response.json()["rows"]] == [True, True, False]


def _timeless(value: Any) -> Any:
    """``value`` without what differs from one solve of the same plan to the next: the measured
    solve times and a problem's request id."""
    if isinstance(value, dict):
        drop = {"solve_time_ms", "request_id"}
        return {k: _timeless(v) for k, v in value.items() if k not in drop}
    if isinstance(value, list):
        return [_timeless(v) for v in value]
    return value


def _cluster_runs(scheduler: str) -> int:
    """Tasks of sweeps (``api.sweeps._run``: dask's key prefix ``run``) the scheduler has seen
    finish (enter the ``memory`` state)."""
    from distributed import Client

    def count(dask_scheduler: Any) -> int:
        prefix = dask_scheduler.task_prefixes.get("run")
        return 0 if prefix is None else int(prefix.state_counts.get("memory", 0))

    with Client(scheduler, timeout=START_TIMEOUT_S) as client:
        return int(client.run_on_scheduler(count))


def test_simulate_on_the_cluster_prints_the_in_process_json(
    scheduler: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every run of every seed, in seed order, and the summary: the same numbers as the same
    command run in this process (the noisy scenario's seeds differ, so the order shows)."""
    argv = ["simulate", "--scenario", SIM_SCENARIO, "--seeds", "3", "--steps", "8", "--json"]
    assert main(argv) == 0
    serial = json.loads(capsys.readouterr().out)
    before = _cluster_runs(scheduler)
    assert main([*argv, "--scheduler", scheduler]) == 0
    on_cluster = json.loads(capsys.readouterr().out)
    assert _cluster_runs(scheduler) - before == 3  # one task a seed ran on the cluster
    assert on_cluster == serial
    runs = [json.dumps(r, sort_keys=True) for r in serial["runs"]]
    assert len(set(runs)) == 3  # three different runs, in the same order


# --- a local cluster ---------------------------------------------------------------------------


def test_tune_on_a_local_cluster_of_two_workers_prints_the_in_process_table(
    serial_trials: list[tuning.Trial], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["tune", "--scenario", TUNE_SCENARIO, "--seeds", str(len(TUNE_SEEDS))]
    argv += ["--trials", str(TUNE_TRIALS), "--seed", str(TUNE_SEED), "--workers", "2"]
    assert main(argv) == 0
    expected = format_trials(TUNE_SCENARIO, TUNE_SEEDS, serial_trials, TUNE_SEED)
    assert capsys.readouterr().out == expected + "\n"


# --- errors ------------------------------------------------------------------------------------


def _closed_port() -> int:
    with socket.socket() as sock:  # bound, never listening, then closed: nobody answers there
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--scheduler", "tcp://127.0.0.1:{port}", "--scheduler-timeout-s", "0.5"],
            "cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 0.5 s",
        ),
        (["--scheduler", "http://127.0.0.1:{port}"], "invalid Dask scheduler address"),
        (["--workers", "0"], "--workers: must be in [1, 64], got 0"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:{port}"], "--scheduler and --workers"),
        (["--scheduler-timeout-s", "0"], "--scheduler-timeout-s: must be > 0"),
    ],
)
def test_an_unreachable_scheduler_or_a_bad_option_is_one_line_and_exit_2(
    extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    port = _closed_port()
    argv = ["tune", "--scenario", TUNE_SCENARIO, "--seeds", "1", "--trials", "1"]
    assert main([*argv, *(a.format(port=port) for a in extra)]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("roadheader: "), err
    assert message.format(port=port) in err


def test_simulate_with_an_unreachable_scheduler_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    port = _closed_port()
    argv = ["simulate", "--scenario", TUNE_SCENARIO, "--seeds", "1", "--steps", "2"]
    address = f"tcp://127.0.0.1:{port}"
    assert main([*argv, "--scheduler", address, "--scheduler-timeout-s", "0.5"]) == EXIT_INVALID
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot reach the Dask scheduler at {address}" in err, err


def test_the_environment_names_the_scheduler_and_workers_overrides_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    port = _closed_port()
    monkeypatch.setenv("ROADHEADER_DASK_SCHEDULER", f"tcp://127.0.0.1:{port}")
    argv = ["tune", "--scenario", TUNE_SCENARIO, "--seeds", "1", "--trials", "1"]
    assert main([*argv, "--scheduler-timeout-s", "0.5"]) == EXIT_INVALID
    assert f"tcp://127.0.0.1:{port}" in capsys.readouterr().err
    assert main([*argv, "--workers", "0"]) == EXIT_INVALID  # --workers wins: its own check
    assert "--workers" in capsys.readouterr().err


@pytest.mark.anyio
async def test_the_service_answers_503_when_its_scheduler_is_unreachable(tmp_path: Path) -> None:
    body = {
        "base": {"start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}},
        "variants": [{"name": "a"}],
    }
    address = f"tcp://127.0.0.1:{_closed_port()}"
    async with service(tmp_path, warm_steps=(), dask_scheduler=address, queue_wait_s=0.5) as c:
        response = await raw(c).post("/v1/plans/compare", json=body)
    assert response.status_code == 503, response.text
    assert "Retry-After" in response.headers
    assert address in response.json()["detail"]
