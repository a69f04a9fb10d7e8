"""Tracking sessions over HTTP: a whole session against a simulated machine, idempotent retries,
sequence conflicts, cancelling, and a session that continues across a restart of the app."""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from pydantic import BaseModel

from api import schemas
from api.client import AsyncRoadheaderClient, ProblemError
from api.main import create_app
from api.problems import PROBLEM_BASE
from api.schemas import MeasurementOut, SessionCreateModel
from api.sessions import state_from_json, state_to_json, tracker_config_from_json
from planner.control.tracking import start, step
from planner.model.vehicle import Vehicle
from planner.sim.plant import NoiseModel, Plant
from tests.api.conftest import (
    SESSION_BODY,
    STEP_S,
    TRACKING_PLAN_REQUEST,
    WORKED_START,
    pose_json,
    raw,
    running,
    service,
    settings_for,
    wait_ready,
    wheel_rad_per_step,
)

pytestmark = pytest.mark.anyio

MEASUREMENT_KEYS = {
    "sequence",
    "estimate",
    "pose_error",
    "command",
    "reference_index",
    "replanned",
    "status",
}


@pytest.fixture(scope="module")
def directory(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("sessions")


@pytest.fixture(scope="module")
async def client(directory: Path) -> AsyncIterator[AsyncRoadheaderClient]:
    async with service(directory, warm_steps=(20,)) as c:
        yield c


def _start_pose() -> np.ndarray:
    return np.array([WORKED_START["x_m"], WORKED_START["y_m"], math.radians(95.0)])


async def _drive(
    client: AsyncRoadheaderClient,
    session_id: str,
    plant: Plant,
    steps: int,
    first: int = 1,
) -> tuple[list[MeasurementOut], list[dict[str, float]]]:
    """Send ``steps`` measurements of ``plant`` from sequence ``first``, driving it by the
    commands; returns the answers and the poses sent."""
    answers, poses = [], []
    for k in range(first, first + steps):
        pose = pose_json(plant.measure())
        out = await client.send_measurement(session_id, k, pose)
        answers.append(out)
        poses.append(pose)
        plant.step(*wheel_rad_per_step(out.command, STEP_S))
        if out.status != "executing":
            break
    return answers, poses


async def test_a_whole_session_against_the_simulated_machine(
    client: AsyncRoadheaderClient,
) -> None:
    created = await client.create_session(SESSION_BODY)
    assert created.status == "executing"
    assert created.next_sequence == 1
    assert created.session_id.startswith("ses-")
    assert created.plan.metrics.transition_steps > 0
    plant = Plant(_start_pose(), Vehicle(), NoiseModel(), seed=3)
    answers, _ = await _drive(client, created.session_id, plant, 12)
    assert [a.sequence for a in answers] == list(range(1, 13))
    assert [a.reference_index for a in answers[:3]] == [0, 1, 2]
    assert all(a.status == "executing" for a in answers)
    # the machine is driven back toward the line x = 2 m
    assert abs(plant.pose[0] - 2.0) < 1.2
    first = answers[0]
    assert abs(first.estimate.pose.x_m - 0.8) < 0.2  # the start pose, filtered
    assert 0.0 <= first.estimate.slip_left < 1.0
    assert first.command.v_m_per_step > 0
    session = await client.get_session(created.session_id)
    assert session.status == "executing"
    assert session.next_sequence == 13
    assert [h.sequence for h in session.history] == list(range(1, 13))
    assert [h.response for h in session.history] == answers
    assert session.history[0].request.pose.x_m == pytest.approx(first.estimate.pose.x_m, abs=0.2)


async def test_measurement_answer_has_the_contract_shape(client: AsyncRoadheaderClient) -> None:
    created = await client.create_session(SESSION_BODY)
    response = await raw(client).post(
        f"/v1/sessions/{created.session_id}/measurements",
        json={"sequence": 1, "pose": WORKED_START, "measured_at": "2026-01-02T03:04:05Z"},
    )
    assert response.status_code == 200, response.text
    data = response.json()
    assert set(data) >= MEASUREMENT_KEYS
    assert set(data["estimate"]) == {"pose", "slip_left", "slip_right"}
    assert set(data["pose_error"]) == {"along_m", "lateral_m", "heading_deg"}
    assert {"v_m_per_step", "turn_deg_per_step", "wheel_speeds"} <= set(data["command"])
    assert data["status"] in {"executing", "succeeded", "aborted"}
    history = (await client.get_session(created.session_id)).history
    assert history[0].request.measured_at is not None


async def test_a_retry_returns_the_stored_answer_and_does_not_advance(
    client: AsyncRoadheaderClient,
) -> None:
    created = await client.create_session(SESSION_BODY)
    sid = created.session_id
    url = f"/v1/sessions/{sid}/measurements"
    body = {"sequence": 1, "pose": WORKED_START}
    first = await raw(client).post(url, json=body)
    again = await raw(client).post(url, json=body)
    assert first.status_code == again.status_code == 200
    assert again.content == first.content  # byte for byte the stored answer
    second = {"sequence": 2, "pose": {"x_m": 0.81, "y_m": 0.2, "heading_deg": 94.0}}
    assert (await raw(client).post(url, json=second)).status_code == 200
    # an old sequence, identical: still the stored answer
    assert (await raw(client).post(url, json=body)).content == first.content
    assert (await client.get_session(sid)).next_sequence == 3


def _declared(app: FastAPI, method: str, path: str, status: int = 200) -> type[BaseModel]:
    """The model of the answer that the app's OpenAPI schema declares for ``method path``."""
    response = app.openapi()["paths"][path][method.lower()]["responses"][str(status)]
    name = response["content"]["application/json"]["schema"]["$ref"].rsplit("/", 1)[1]
    model = getattr(schemas, name)
    assert isinstance(model, type) and issubclass(model, BaseModel)
    return model


async def test_answers_are_their_declared_models_and_a_replay_is_the_first_answer_byte_for_byte(
    tmp_path: Path,
) -> None:
    """Every answer validates against its route's response model and is that model's own
    serialisation; a retried measurement or relocalisation gets the stored bytes of its first
    answer (a relocalisation replans: its answer carries a whole plan)."""
    app = create_app(settings_for(tmp_path, warm_steps=(20,)))
    async with running(app) as client:
        await wait_ready(client)
        http = raw(client)

        def check(method: str, path: str, content: bytes, status: int = 200) -> BaseModel:
            answer = _declared(app, method, path, status).model_validate_json(content)
            assert answer.model_dump_json().encode() == content
            return answer

        plan = await http.post("/v1/plans", json=SESSION_BODY["plan_request"])
        assert plan.status_code == 200, plan.text
        check("POST", "/v1/plans", plan.content)
        created = await http.post("/v1/sessions", json=SESSION_BODY)
        assert created.status_code == 201, created.text
        check("POST", "/v1/sessions", created.content, 201)
        sid = created.json()["session_id"]
        assert created.headers["location"] == f"/v1/sessions/{sid}"
        entries = [
            ("measurements", {"sequence": 1, "pose": WORKED_START}),
            ("relocalise", {"sequence": 2, "pose": {"x_m": 0.9, "y_m": 0.3, "heading_deg": 93.0}}),
        ]
        for kind, body in entries:
            path = f"/v1/sessions/{{session_id}}/{kind}"
            first = await http.post(f"/v1/sessions/{sid}/{kind}", json=body)
            assert first.status_code == 200, first.text
            answer = check("POST", path, first.content)
            assert isinstance(answer, MeasurementOut)
            assert answer.replanned == (kind == "relocalise") and (answer.plan is not None) == (
                kind == "relocalise"
            )
            again = await http.post(f"/v1/sessions/{sid}/{kind}", json=body)
            assert again.status_code == 200
            assert again.content == first.content
            stored = app.state.store.get_measurement(sid, body["sequence"])
            assert stored is not None and stored.response_json.encode() == first.content
        session = await http.get(f"/v1/sessions/{sid}")
        assert session.status_code == 200
        check("GET", "/v1/sessions/{session_id}", session.content)
        assert session.json()["created_at"].endswith("+00:00")  # as the answers always had it


async def test_sequence_conflicts_are_409_with_expected_and_got(
    client: AsyncRoadheaderClient,
) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    with pytest.raises(ProblemError) as gap:
        await client.send_measurement(sid, 2, WORKED_START)
    assert gap.value.status == 409
    assert gap.value.kind == "sequence-conflict"
    assert gap.value.problem is not None
    assert (gap.value.problem.expected, gap.value.problem.got) == (1, 2)
    await client.send_measurement(sid, 1, WORKED_START)
    other = dict(WORKED_START, x_m=0.9)
    with pytest.raises(ProblemError) as changed:
        await client.send_measurement(sid, 1, other)
    assert changed.value.status == 409
    assert changed.value.problem is not None
    assert (changed.value.problem.expected, changed.value.problem.got) == (2, 1)
    assert (await client.get_session(sid)).next_sequence == 2


async def test_unknown_sessions_are_404(client: AsyncRoadheaderClient) -> None:
    for call in (
        client.get_session("ses-nope"),
        client.cancel_session("ses-nope"),
        client.send_measurement("ses-nope", 1, WORKED_START),
    ):
        with pytest.raises(ProblemError) as info:
            await call
        assert info.value.status == 404
        assert info.value.type == PROBLEM_BASE + "session-not-found"


async def test_a_cancelled_session_takes_no_measurements(client: AsyncRoadheaderClient) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    await client.send_measurement(sid, 1, WORKED_START)
    cancelled = await client.cancel_session(sid)
    assert cancelled.status == "cancelled"
    assert (await client.cancel_session(sid)).status == "cancelled"  # harmless twice
    with pytest.raises(ProblemError) as info:
        await client.send_measurement(sid, 2, WORKED_START)
    assert (info.value.status, info.value.kind) == (409, "session-closed")
    # the accepted measurement is still answered on retry
    assert (await client.send_measurement(sid, 1, WORKED_START)).sequence == 1


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"plan_request": {"start": WORKED_START, "roadway": {"width_m": 2.0}}}, None),
        ({"controller": {"k1_per_step": 1.5}}, "controller.k1_per_step"),
        ({"filter": {"kind": "kalman"}}, "filter.kind"),
        ({"filter": {"slip_low": 0.3, "slip_high": 0.2}}, "filter.slip_high"),
        ({"replan": {"lateral_threshold_m": math.nan}}, "replan.lateral_threshold_m"),
        ({"horizon_steps": 0}, "horizon_steps"),
    ],
)
async def test_invalid_session_bodies_are_422_naming_the_field(
    client: AsyncRoadheaderClient, patch: dict[str, Any], field: str | None
) -> None:
    body = {**SESSION_BODY, **patch}
    response = await raw(client).post(
        "/v1/sessions", content=json.dumps(body), headers={"content-type": "application/json"}
    )
    assert response.status_code == 422, response.text
    fields = [e["field"] for e in response.json()["errors"]]
    assert (field or "plan_request.roadway.width_m") in fields


async def test_an_infeasible_session_plan_is_422_plan_infeasible(
    client: AsyncRoadheaderClient,
) -> None:
    body = {
        **SESSION_BODY,
        "plan_request": {**TRACKING_PLAN_REQUEST, "limits": {"max_steps": 3}},
    }
    with pytest.raises(ProblemError) as info:
        await client.create_session(body)
    assert (info.value.status, info.value.kind) == (422, "plan-infeasible")
    assert all(b.requirement.startswith("plan_request.") for b in info.value.blocking)


def test_tracker_state_round_trips_through_json_exactly() -> None:
    config_json = SessionCreateModel.model_validate(SESSION_BODY).model_dump_json()
    config = tracker_config_from_json(config_json)
    state, _ = start(config)
    z = _start_pose()
    for k in range(3):
        state, _ = step(config, state, z + np.array([0.01 * k, 0.2 * k, 0.0]))
    text = state_to_json(state)
    again = state_from_json(text)
    assert again == state
    assert state_to_json(again) == text
    assert again.belief_cov is not None and isinstance(again.belief_cov[0], tuple)


def _comparable(answer: MeasurementOut) -> dict[str, Any]:
    """An answer without what legitimately differs between two sessions (ids, solve times)."""
    data = answer.model_dump()
    if data["plan"] is not None:
        data["plan"] = {"steps": data["plan"]["steps"], "metrics": data["plan"]["metrics"]}
    return data


async def test_a_session_continues_exactly_after_a_restart(
    client: AsyncRoadheaderClient, tmp_path: Path
) -> None:
    """12 measurements in one app; then 6 in an app, 6 more in a new app on the same file."""
    plant = Plant(_start_pose(), Vehicle(), NoiseModel(), seed=11)
    uninterrupted = await client.create_session(SESSION_BODY)
    reference, poses = await _drive(client, uninterrupted.session_id, plant, 12)
    assert len(reference) == 12

    async with service(tmp_path, warm_steps=(20,)) as first_app:
        created = await first_app.create_session(SESSION_BODY)
        sid = created.session_id
        before = [await first_app.send_measurement(sid, k + 1, poses[k]) for k in range(6)]
    async with service(tmp_path, warm_steps=(20,)) as second_app:
        # a retry of the last accepted measurement is answered from the ledger
        assert await second_app.send_measurement(sid, 6, poses[5]) == before[-1]
        after = [await second_app.send_measurement(sid, k + 1, poses[k]) for k in range(6, 12)]
        session = await second_app.get_session(sid)
    assert [_comparable(a) for a in before + after] == [_comparable(a) for a in reference]
    assert session.next_sequence == 13
    assert [h.response for h in session.history] == before + after


async def test_concurrent_copies_of_a_measurement_are_accepted_once(
    client: AsyncRoadheaderClient,
) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    url = f"/v1/sessions/{sid}/measurements"
    body = {"sequence": 1, "pose": WORKED_START}
    responses = await asyncio.gather(*(raw(client).post(url, json=body) for _ in range(4)))
    assert {r.status_code for r in responses} == {200}
    assert len({r.content for r in responses}) == 1
    session = await client.get_session(sid)
    assert session.next_sequence == 2
    assert len(session.history) == 1
