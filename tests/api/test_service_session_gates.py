"""Measurement gates of tracking sessions over HTTP: outliers, heading jumps, poses off the line,
the holding state, relocalisation (and its idempotent replay), and a failed replan."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
import pytest

from api.client import AsyncRoadheaderClient, ProblemError
from api.schemas import MeasurementOut
from planner.model.vehicle import Vehicle
from planner.sim.plant import NoiseModel, Plant
from tests.api.conftest import (
    SESSION_BODY,
    STEP_S,
    WORKED_START,
    pose_json,
    raw,
    service,
    wheel_rad_per_step,
)

pytestmark = pytest.mark.anyio


@pytest.fixture(scope="module")
def directory(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("session-gates")


@pytest.fixture(scope="module")
async def client(directory: Path) -> AsyncIterator[AsyncRoadheaderClient]:
    async with service(directory, warm_steps=(20,)) as c:
        yield c


def _plant(seed: int = 3) -> Plant:
    start = np.array([WORKED_START["x_m"], WORKED_START["y_m"], math.radians(95.0)])
    return Plant(start, Vehicle(), NoiseModel(), seed)


async def _good(
    client: AsyncRoadheaderClient, sid: str, plant: Plant, first: int, steps: int
) -> list[MeasurementOut]:
    """``steps`` true measurements from sequence ``first``, driving the plant; each answer is
    checked against the true pose it was measured at (within 0.2 m)."""
    answers = []
    for k in range(first, first + steps):
        truth = plant.pose.copy()
        out = await client.send_measurement(sid, k, pose_json(plant.measure()))
        assert _distance_m(out, truth) < 0.2
        answers.append(out)
        plant.step(*wheel_rad_per_step(out.command, STEP_S))
    return answers


def _distance_m(out: MeasurementOut, pose: np.ndarray) -> float:
    p = out.estimate.pose
    return float(np.hypot(p.x_m - pose[0], p.y_m - pose[1]))


def _zero(out: MeasurementOut) -> bool:
    ws = out.command.wheel_speeds
    return (ws.left_rad_s, ws.right_rad_s, out.command.v_m_per_step) == (0.0, 0.0, 0.0)


async def test_the_issues_outlier_holds_and_relocalise_resumes(
    client: AsyncRoadheaderClient,
) -> None:
    """Measurements 1-2 good, then x = 1000 m at sequence 3 (issue 8)."""
    sid = (await client.create_session(SESSION_BODY)).session_id
    plant = _plant()
    good = await _good(client, sid, plant, 1, 2)
    assert all(a.measurement.accepted and a.faults == [] for a in good)
    truth = plant.pose.copy()
    outlier = dict(pose_json(truth), x_m=1000.0)
    out = await client.send_measurement(sid, 3, outlier)
    assert out.status == "holding"
    assert (out.measurement.accepted, out.measurement.reason) == (False, "outside-corridor")
    assert _zero(out)
    assert {f.kind for f in out.faults} == {"measurement-rejected", "holding"}
    assert _distance_m(out, truth) < 0.2  # the estimate is not moved
    assert max(abs(out.estimate.slip_left - 0.225), abs(out.estimate.slip_right - 0.225)) < 0.1
    # the next correct poses: still holding, zero wheel speeds, not fused
    for k in (4, 5):
        held = await client.send_measurement(sid, k, pose_json(plant.measure()))
        assert (held.status, held.measurement.reason) == ("holding", "holding")
        assert _zero(held)
        assert _distance_m(held, truth) < 0.2
    session = await client.get_session(sid)
    assert (session.status, session.next_sequence) == ("holding", 6)
    # relocalise at the true pose: executing again, with a plan from there
    fix = pose_json(plant.pose)
    url = f"/v1/sessions/{sid}/relocalise"
    first = await raw(client).post(url, json={"sequence": 6, "pose": fix})
    assert first.status_code == 200, first.text
    back = MeasurementOut.model_validate_json(first.content)
    assert back.status == "executing", back.faults
    assert back.replanned and back.plan is not None
    assert back.plan.plan_id.endswith("-plan-1")
    assert back.sequence == 6
    assert back.measurement.accepted
    assert _distance_m(back, plant.pose) < 1e-9
    assert back.command.v_m_per_step > 0.0
    # the replay is idempotent; another body is a conflict
    again = await raw(client).post(url, json={"sequence": 6, "pose": fix})
    assert again.status_code == 200
    assert again.content == first.content
    with pytest.raises(ProblemError) as changed:
        await client.relocalise(sid, 6, dict(fix, x_m=fix["x_m"] + 0.1))
    assert (changed.value.status, changed.value.kind) == (409, "sequence-conflict")
    assert changed.value.problem is not None
    assert (changed.value.problem.expected, changed.value.problem.got) == (7, 6)
    plant.step(*wheel_rad_per_step(back.command, STEP_S))
    (nxt,) = await _good(client, sid, plant, 7, 1)
    assert nxt.status == "executing" and nxt.measurement.accepted
    session = await client.get_session(sid)
    assert session.status == "executing"
    assert [h.kind for h in session.history] == ["measurement"] * 5 + ["relocalise", "measurement"]
    assert session.history[5].response == back


async def test_an_outlier_in_the_corridor_is_rejected_and_the_next_pose_accepted(
    client: AsyncRoadheaderClient,
) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    plant = _plant(seed=8)
    await _good(client, sid, plant, 1, 4)
    truth = plant.pose.copy()
    outlier = dict(pose_json(truth), y_m=float(truth[1]) + 50.0)  # along the line
    out = await client.send_measurement(sid, 5, outlier)
    assert out.status == "executing"
    assert (out.measurement.accepted, out.measurement.reason) == (False, "step-length")
    assert out.measurement.innovation_mahalanobis is not None
    assert out.measurement.innovation_mahalanobis > 100.0
    assert [f.kind for f in out.faults] == ["measurement-rejected"]
    assert _distance_m(out, truth) < 0.2
    assert out.command.wheel_speeds.left_rad_s >= 0.0
    assert out.command.wheel_speeds.right_rad_s >= 0.0
    plant.step(*wheel_rad_per_step(out.command, STEP_S))
    (nxt,) = await _good(client, sid, plant, 6, 1)  # within 0.2 m of its truth
    assert nxt.measurement.accepted and nxt.measurement.reason is None
    assert nxt.measurement.innovation_mahalanobis is not None
    assert nxt.measurement.innovation_mahalanobis < 4.6


async def test_three_outliers_hold_with_zero_wheel_speeds(client: AsyncRoadheaderClient) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    plant = _plant(seed=9)
    await _good(client, sid, plant, 1, 3)
    statuses = []
    for k in range(4, 7):
        truth = plant.pose
        out = await client.send_measurement(
            sid, k, dict(pose_json(truth), y_m=float(truth[1]) + 30.0 + k)
        )
        statuses.append(out.status)
        assert not out.measurement.accepted
        plant.step(*wheel_rad_per_step(out.command, STEP_S))
    assert statuses == ["executing", "executing", "holding"]
    assert _zero(out)
    assert (await client.get_session(sid)).status == "holding"


async def test_a_heading_jump_never_commands_counter_rotating_tracks(
    client: AsyncRoadheaderClient,
) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    plant = _plant(seed=4)
    await _good(client, sid, plant, 1, 3)
    pose = pose_json(plant.pose)
    out = await client.send_measurement(sid, 4, dict(pose, heading_deg=pose["heading_deg"] + 93.0))
    assert (out.measurement.accepted, out.measurement.reason) == (False, "turn")
    assert out.command.wheel_speeds.left_rad_s >= 0.0
    assert out.command.wheel_speeds.right_rad_s >= 0.0
    assert abs(out.estimate.pose.heading_deg - pose["heading_deg"]) < 10.0


async def test_a_pose_29_m_off_the_line_holds(client: AsyncRoadheaderClient) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    plant = _plant(seed=5)
    await _good(client, sid, plant, 1, 2)
    out = await client.send_measurement(sid, 3, dict(pose_json(plant.pose), x_m=2.0 + 29.0))
    assert out.status == "holding"
    assert out.measurement.reason == "outside-corridor"
    assert _zero(out)


async def test_a_failed_replan_is_a_fault_not_swallowed(client: AsyncRoadheaderClient) -> None:
    # 35 deg off the start heading, 0.5 m further out: inside the start gate, but no plan from
    # there meets the terminal tolerance within 20 steps
    sid = (await client.create_session(SESSION_BODY)).session_id
    out = await client.send_measurement(sid, 1, {"x_m": 0.3, "y_m": 0.0, "heading_deg": 130.0})
    assert out.measurement.accepted
    assert not out.replanned
    assert out.status == "executing"
    (fault,) = out.faults
    assert fault.kind == "replan-failed"
    assert "PlanInfeasible" in fault.detail


async def test_relocalise_shares_the_sequence_counter_and_checks_it(
    client: AsyncRoadheaderClient,
) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    await client.send_measurement(sid, 1, WORKED_START)
    # a relocalise with the body of the accepted measurement 1 is not its retry
    with pytest.raises(ProblemError) as info:
        await client.relocalise(sid, 1, WORKED_START)
    assert (info.value.status, info.value.kind) == (409, "sequence-conflict")
    with pytest.raises(ProblemError) as gap:
        await client.relocalise(sid, 5, WORKED_START)
    assert gap.value.status == 409
    # an executing session may be relocalised too
    out = await client.relocalise(sid, 2, WORKED_START)
    assert (out.sequence, out.status, out.replanned) == (2, "executing", True)
    with pytest.raises(ProblemError) as old:
        await client.send_measurement(sid, 2, WORKED_START)  # not the relocalise's retry
    assert old.value.status == 409
    await client.cancel_session(sid)
    with pytest.raises(ProblemError) as closed:
        await client.relocalise(sid, 3, WORKED_START)
    assert (closed.value.status, closed.value.kind) == (409, "session-closed")
    with pytest.raises(ProblemError) as missing:
        await client.relocalise("ses-nope", 1, WORKED_START)
    assert missing.value.status == 404


async def test_a_relocalisation_off_the_corridor_is_422_and_keeps_the_sequence(
    client: AsyncRoadheaderClient,
) -> None:
    sid = (await client.create_session(SESSION_BODY)).session_id
    with pytest.raises(ProblemError) as info:
        await client.relocalise(sid, 1, {"x_m": 40.0, "y_m": 0.0, "heading_deg": 90.0})
    assert (info.value.status, info.value.kind) == (422, "invalid-input")
    assert "pose" in info.value.fields
    assert (await client.get_session(sid)).next_sequence == 1


async def test_gate_parameters_are_validated_naming_the_field(
    client: AsyncRoadheaderClient,
) -> None:
    for gate, field in (
        ({"innovation_probability": 1.5}, "gate.innovation_probability"),
        ({"max_consecutive_rejections": 0}, "gate.max_consecutive_rejections"),
        ({"corridor_margin_m": -1.0}, "gate.corridor_margin_m"),
        ({"teleport": True}, "gate.teleport"),
    ):
        response = await raw(client).post("/v1/sessions", json={**SESSION_BODY, "gate": gate})
        assert response.status_code == 422, response.text
        assert field in [e["field"] for e in response.json()["errors"]]


async def test_a_stricter_gate_from_the_request_is_used(client: AsyncRoadheaderClient) -> None:
    body = {**SESSION_BODY, "gate": {"max_consecutive_rejections": 1}}
    sid = (await client.create_session(body)).session_id
    plant = _plant(seed=6)
    await _good(client, sid, plant, 1, 2)
    out = await client.send_measurement(
        sid, 3, dict(pose_json(plant.pose), y_m=float(plant.pose[1]) + 20.0)
    )
    assert out.status == "holding"
    assert out.measurement.reason == "step-length"
