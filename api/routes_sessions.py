"""Tracking sessions: ``POST /v1/sessions``, ``GET``/``DELETE /v1/sessions/{id}``,
``POST /v1/sessions/{id}/measurements`` and ``POST /v1/sessions/{id}/relocalise``.

Every route returns its response model. The one exception is the replay of a measurement or a
relocalisation: an identical retry is answered with the stored bytes of the first answer, so the
two are byte for byte the same (the first answer is the model's serialisation, and those bytes
are what the service stored).
"""

from __future__ import annotations

from fastapi import APIRouter
from starlette.responses import Response

from api.problem_hints import hint_radians
from api.problems import responses
from api.schemas import (
    MeasurementModel,
    MeasurementOut,
    RelocaliseModel,
    SessionCreatedOut,
    SessionCreateModel,
    SessionOut,
)
from api.sessions import SessionService, StoredAnswer

JSON = "application/json"


def _answer(answer: MeasurementOut | StoredAnswer) -> MeasurementOut | Response:
    """A new answer as its model; a replay as the bytes it was first sent as."""
    if isinstance(answer, StoredAnswer):
        return Response(answer.json, media_type=JSON)
    return answer


def build(service: SessionService) -> APIRouter:
    """The session routes over ``service``."""
    router = APIRouter(prefix="/v1/sessions", tags=["sessions"])

    @router.post(
        "",
        status_code=201,
        response_model=SessionCreatedOut,
        responses=responses(),
        operation_id="createSession",
        summary="Plan and open a tracking session",
    )
    async def create_session(body: SessionCreateModel, response: Response) -> SessionCreatedOut:
        """Plan from ``plan_request`` (with the tracker's margins on the step and turn limits)
        and open a session whose first measurement (sequence 1) is the pose the machine starts
        from. The session's state is stored; it survives a restart of the server."""
        with hint_radians("plan_request.start", body.plan_request.start):
            created = await service.create(body)
        response.headers["Location"] = f"/v1/sessions/{created.session_id}"
        return created

    @router.get(
        "/{session_id}",
        response_model=SessionOut,
        responses=responses(404),
        operation_id="getSession",
        summary="A session's status, plan and history",
    )
    async def get_session(session_id: str) -> SessionOut:
        """Status ("executing", "holding", "succeeded", "aborted" or "cancelled"), the current
        plan, and every accepted measurement and relocalisation (``kind``) with the answer it
        got, in sequence order."""
        return await service.get(session_id)

    @router.delete(
        "/{session_id}",
        response_model=SessionOut,
        responses=responses(404),
        operation_id="cancelSession",
        summary="Cancel a session",
    )
    async def cancel_session(session_id: str) -> SessionOut:
        """Cancel an open session: its status becomes "cancelled" and it takes no more
        measurements (409 session-closed). A finished session keeps its status; cancelling
        twice is harmless."""
        return await service.cancel(session_id)

    @router.post(
        "/{session_id}/measurements",
        response_model=MeasurementOut,
        responses=responses(404, 409),
        operation_id="sendMeasurement",
        summary="Send one UWB pose, get the next command",
    )
    async def send_measurement(
        session_id: str, body: MeasurementModel
    ) -> MeasurementOut | Response:
        """Gate the pose (corridor, step length, turn, the filter's innovation), fuse it if it
        passes, compare the estimate with the plan's reference, replan if needed, and answer
        the command for the next step; ``measurement`` says whether the pose was fused and
        ``faults`` what went wrong. A holding session answers zero wheel speeds. The answer is
        stored before it is sent; retrying the same sequence with the same body returns it
        again without advancing the session. Any other sequence than the next one (or a retry
        with another body) is 409 sequence-conflict with ``expected`` and ``got``."""
        return _answer(await service.measure(session_id, body))

    @router.post(
        "/{session_id}/relocalise",
        response_model=MeasurementOut,
        responses=responses(404, 409),
        operation_id="relocaliseSession",
        summary="Re-initialise the filter at a known pose and plan again from it",
    )
    async def relocalise_session(
        session_id: str, body: RelocaliseModel
    ) -> MeasurementOut | Response:
        """Take ``pose`` as the machine's pose (a survey fix, not gated), re-initialise the
        filter there, plan again from it and answer the first command of the new plan: a
        holding session is "executing" again. It takes the session's next sequence, shared
        with measurements, and is idempotent like them (the same sequence and body: the stored
        answer; another body: 409 sequence-conflict)."""
        return _answer(await service.relocalise(session_id, body))

    return router
