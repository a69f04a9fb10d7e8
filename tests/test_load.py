"""The same request gives the same answer on a loaded machine (issue 8).

The quiet answers are computed first; then CPU hogs start, two per core, and every request is
asked again while they run: the standard plans (equal to the bit, with the same candidate
solves), infeasibility diagnoses (the same message and relaxations), a closed-loop run (which
replans), ``roadheader plan --json`` in a fresh process (the same JSON, less the timings,
which measure the run and are not part of the answer), and over HTTP, through the service's real
worker processes, a plan and a tracking session of 12 measurements from a seeded simulated
machine (the same answers, less ids and timings). Nothing may differ: the planner reads no
clock, so load can only make it slower.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.model.errors import PlanInfeasible, Relaxation
from planner.model.plan import Plan
from planner.model.problem import PlanRequest, Requirements
from planner.model.vehicle import Vehicle
from planner.planning.search import plan
from planner.sim.plant import NoiseModel, Plant
from planner.sim.scenarios import scenario
from planner.sim.simulation import simulate
from tests.api.conftest import (
    PLAN_BODY,
    SESSION_BODY,
    STEP_S,
    WORKED_START,
    pose_json,
    raw,
    service,
    wheel_rad_per_step,
)
from tests.common import OFF_LINE_STARTS, ON_LINE_STARTS, request
from tests.servers import checkout_pythonpath

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
HOGS_PER_CORE = 2
CLI = [sys.executable, "-m", "api.cli", "plan", "--start", "0.8,0.0,95", "--json"]
PLANS = {str(start): request(*start) for start in OFF_LINE_STARTS + ON_LINE_STARTS}
INFEASIBLE = {
    "head_may_not_cross": request(requirements=Requirements(head_may_cross_centre_line=False)),
    "constant_controls": request(requirements=Requirements(constant_controls=True)),
}
SIMULATION = ("traj1-noisy-svdukf", 12, 3)
"""Scenario, steps and seed of the closed-loop run."""

# the hog ends by itself when this process is gone (its parent changes), should the fixture not
_HOG = "import os\nppid = os.getppid()\nwhile os.getppid() == ppid:\n    sum(range(100_000))\n"


@dataclass(frozen=True)
class PlanAnswer:
    """Everything a plan answers, but its timings."""

    v: bytes
    omega: bytes
    candidates: tuple[Any, ...]
    metrics: Any

    @staticmethod
    def of(p: Plan) -> PlanAnswer:
        return PlanAnswer(
            p.v.tobytes(),  # to the bit
            p.omega.tobytes(),
            tuple(replace(c, solve_time_ms=0.0) for c in p.solver.candidates),
            p.metrics,
        )


def diagnosis(req: PlanRequest) -> tuple[str, tuple[Relaxation, ...]]:
    with pytest.raises(PlanInfeasible) as info:
        plan(req)
    return info.value.message, info.value.blocking


def closed_loop() -> tuple[Any, ...]:
    """The run's metrics and every true pose, to the bit."""
    name, steps, seed = SIMULATION
    run = simulate(scenario(name, seed=seed, steps=steps))
    return (run.metrics, *(s.true_pose.tobytes() for s in run.steps))


_RUN_KEYS = {
    "solve_time_ms",
    "refine_time_ms",
    "session_id",
    "plan_id",
    "created_at",
    "updated_at",
    "recorded_at",
}
"""Answer fields that identify or time one run, not what it answers."""


def _untimed(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _untimed(v) for k, v in node.items() if k not in _RUN_KEYS}
    if isinstance(node, list):
        return [_untimed(v) for v in node]
    return node


def cli_answer() -> Any:
    env = {**os.environ, "PYTHONPATH": checkout_pythonpath()}
    done = subprocess.run(CLI, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return _untimed(json.loads(done.stdout))


SESSION_STEPS = 12


async def _over_http() -> Any:
    """A plan and a whole tracking session through a running service, ids and timings left out.

    The session is driven by a seeded simulated machine (slip and UWB noise), so every
    measurement depends on the commands answered before it, replans included.
    """
    with tempfile.TemporaryDirectory() as directory:
        async with service(Path(directory), warm_steps=(15, 20)) as client:
            http = raw(client)
            planned = await http.post("/v1/plans", json=PLAN_BODY)
            assert planned.status_code == 200, planned.text
            created = await http.post("/v1/sessions", json=SESSION_BODY)
            assert created.status_code == 201, created.text
            session_id = created.json()["session_id"]
            start = np.array([WORKED_START["x_m"], WORKED_START["y_m"], np.radians(95.0)])
            plant = Plant(start, Vehicle(), NoiseModel(), seed=5)
            answers = []
            for k in range(1, SESSION_STEPS + 1):
                out = await client.send_measurement(session_id, k, pose_json(plant.measure()))
                answers.append(out.model_dump(mode="json"))
                plant.step(*wheel_rad_per_step(out.command, STEP_S))
            return _untimed([planned.json(), created.json(), answers])


def http_answers() -> Any:
    return asyncio.run(_over_http())


@dataclass(frozen=True)
class Answers:
    plans: dict[str, PlanAnswer]
    diagnoses: dict[str, tuple[str, tuple[Relaxation, ...]]]
    simulation: Any
    cli: Any
    http: Any


@pytest.fixture(scope="module")
def quiet() -> Answers:
    """The answers before any hog runs."""
    return Answers(
        plans={k: PlanAnswer.of(plan(r)) for k, r in PLANS.items()},
        diagnoses={k: diagnosis(r) for k, r in INFEASIBLE.items()},
        simulation=closed_loop(),
        cli=cli_answer(),
        http=http_answers(),
    )


@pytest.fixture(scope="module")
def hogs(quiet: Answers) -> Iterator[list[subprocess.Popen[bytes]]]:
    """Two busy processes per core, from after the quiet answers to the end of the module."""
    count = HOGS_PER_CORE * (os.cpu_count() or 1)
    procs = [subprocess.Popen([sys.executable, "-c", _HOG]) for _ in range(count)]
    yield procs
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


@pytest.fixture
def loaded(hogs: list[subprocess.Popen[bytes]]) -> Iterator[None]:
    """Fails the test if a hog was not running all through it."""
    assert all(p.poll() is None for p in hogs)
    yield
    assert all(p.poll() is None for p in hogs), "a hog ended: the test did not run under load"


@pytest.mark.parametrize("key", sorted(PLANS))
def test_a_plan_under_load_equals_the_quiet_one_to_the_bit(
    key: str, quiet: Answers, loaded: None
) -> None:
    assert PlanAnswer.of(plan(PLANS[key])) == quiet.plans[key]


@pytest.mark.parametrize("key", sorted(INFEASIBLE))
def test_a_diagnosis_under_load_equals_the_quiet_one(
    key: str, quiet: Answers, loaded: None
) -> None:
    message, blocking = diagnosis(INFEASIBLE[key])
    assert message == quiet.diagnoses[key][0]
    assert blocking == quiet.diagnoses[key][1]


def test_a_closed_loop_run_under_load_equals_the_quiet_one(quiet: Answers, loaded: None) -> None:
    assert closed_loop() == quiet.simulation


def test_the_command_under_load_prints_the_quiet_plan(quiet: Answers, loaded: None) -> None:
    assert cli_answer() == quiet.cli


def test_a_plan_and_a_session_over_http_under_load_equal_the_quiet_ones(
    quiet: Answers, loaded: None
) -> None:
    answers = http_answers()
    assert answers[2][-1]["sequence"] == SESSION_STEPS  # the whole session ran
    assert answers == quiet.http
