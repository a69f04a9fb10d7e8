"""Tracking sessions: ``POST /v1/sessions``, ``GET``/``DELETE /v1/sessions/{id}``,
``POST /v1/sessions/{id}/measurements`` and ``POST /v1/sessions/{id}/relocalise``."""

from __future__ import annotations

from fastapi import APIRouter
from starlette.responses import Response

from api.problems import responses
from api.schemas import (
    MeasurementModel,
    MeasurementOut,
    RelocaliseModel,
    SessionCreatedOut,
    SessionCreateModel,
    SessionOut,
)
from api.sessions import SessionService

JSON = "application/json"


def build(service: SessionService) -> APIRouter:
    """The session routes over ``service``."""
    router = APIRouter(prefix="/v1/sessions", tags=["sessions"])

    @router.post(
        "",
        status_code=201,
        response_model=SessionCreatedOut,
        responses=responses(),
        summary="Plan and open a tracking session",
    )
    async def create_session(body: SessionCreateModel) -> Response:
        """Plan from ``plan_request`` (with the tracker's margins on the step and turn limits)
        and open a session whose first measurement (sequence 1) is the pose the machine starts
        from. The session's state is stored; it survives a restart of the server."""
        session_id, text = await service.create(body)
        return Response(
            text,
            status_code=201,
            media_type=JSON,
            headers={"Location": f"/v1/sessions/{session_id}"},
        )

    @router.get(
        "/{session_id}",
        response_model=SessionOut,
        responses=responses(404),
        summary="A session's status, plan and history",
    )
    async def get_session(session_id: str) -> Response:
        """Status ("executing", "holding", "succeeded", "aborted" or "cancelled"), the current
        plan, and every accepted measurement and relocalisation (``kind``) with the answer it
        got, in sequence order."""
        return Response(await service.get(session_id), media_type=JSON)

    @router.delete(
        "/{session_id}",
        response_model=SessionOut,
        responses=responses(404),
        summary="Cancel a session",
    )
    async def cancel_session(session_id: str) -> Response:
        """Cancel an open session: its status becomes "cancelled" and it takes no more
        measurements (409 session-closed). A finished session keeps its status; cancelling
        twice is harmless."""
        return Response(await service.cancel(session_id), media_type=JSON)

    @router.post(
        "/{session_id}/measurements",
        response_model=MeasurementOut,
        responses=responses(404, 409),
        summary="Send one UWB pose, get the next command",
    )
    async def send_measurement(session_id: str, body: MeasurementModel) -> Response:
        """Gate the pose (corridor, step length, turn, the filter's innovation), fuse it if it
        passes, compare the estimate with the plan's reference, replan if needed, and answer
        the command for the next step; ``measurement`` says whether the pose was fused and
        ``faults`` what went wrong. A holding session answers zero wheel speeds. The answer is
        stored before it is sent; retrying the same sequence with the same body returns it
        again without advancing the session. Any other sequence than the next one (or a retry
        with another body) is 409 sequence-conflict with ``expected`` and ``got``."""
        return Response(await service.measure(session_id, body), media_type=JSON)

    @router.post(
        "/{session_id}/relocalise",
        response_model=MeasurementOut,
        responses=responses(404, 409),
        summary="Re-initialise the filter at a known pose and plan again from it",
    )
    async def relocalise_session(session_id: str, body: RelocaliseModel) -> Response:
        """Take ``pose`` as the machine's pose (a survey fix, not gated), re-initialise the
        filter there, plan again from it and answer the first command of the new plan: a
        holding session is "executing" again. It takes the session's next sequence, shared
        with measurements, and is idempotent like them (the same sequence and body: the stored
        answer; another body: 409 sequence-conflict)."""
        return Response(await service.relocalise(session_id, body), media_type=JSON)

    return router
