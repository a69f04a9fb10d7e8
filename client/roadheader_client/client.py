"""A typed Python client of the v1 service, on httpx: ``RoadheaderClient`` and its async twin.

    >>> from roadheader_client import RoadheaderClient
    >>> with RoadheaderClient("http://127.0.0.1:8000") as client:  # doctest: +SKIP
    ...     plan = client.plan({"start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}})
    ...     plan.metrics.derived_area_m2
    2.47...

Requests are pydantic models of ``roadheader_client.models`` or plain dicts (sent as they are,
so a test can send what a model would refuse); answers are the response models. A problem answer
raises ``ProblemError`` with the problem's fields. The operations themselves (method, path, body,
the answer's model) are ``roadheader_client.ops``'. ``transport`` (e.g. ``httpx.ASGITransport``
for the async client) or a ready ``client`` (e.g. Starlette's ``TestClient``) replace the network.
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from types import TracebackType
from typing import Any

import httpx

from roadheader_client.models import (
    CompareOut,
    CompareRequestModel,
    FieldErrorOut,
    LivezOut,
    MeasurementModel,
    MeasurementOut,
    PlanOut,
    PlanRequestModel,
    PoseModel,
    ProblemOut,
    ReadyzOut,
    RelaxationOut,
    RelocaliseModel,
    SessionCreatedOut,
    SessionCreateModel,
    SessionOut,
    SimulationOut,
    SimulationRequestModel,
)
from roadheader_client.ops import Op, Ops

DEFAULT_TIMEOUT_S = 30.0


class ProblemError(Exception):
    """The service answered with a problem (or another non-2xx status)."""

    def __init__(self, status: int, problem: ProblemOut | None, text: str, headers: httpx.Headers):
        self.status = status
        self.problem = problem
        self.text = text
        self.retry_after_s = _retry_after(headers.get("retry-after"))
        super().__init__(
            f"{status} {problem.type}: {problem.detail}" if problem else f"{status}: {text[:200]}"
        )

    @property
    def type(self) -> str | None:
        return None if self.problem is None else self.problem.type

    @property
    def kind(self) -> str | None:
        """The last part of ``type``: "invalid-input", "plan-infeasible", ..."""
        return None if self.type is None else self.type.rsplit("/", 1)[-1]

    @property
    def detail(self) -> str | None:
        return None if self.problem is None else self.problem.detail

    @property
    def errors(self) -> list[FieldErrorOut]:
        return [] if self.problem is None or self.problem.errors is None else self.problem.errors

    @property
    def fields(self) -> list[str]:
        """The offending field paths of an invalid-input problem."""
        return [e.field for e in self.errors]

    @property
    def blocking(self) -> list[RelaxationOut]:
        return (
            [] if self.problem is None or self.problem.blocking is None else self.problem.blocking
        )


def _retry_after(value: str | None) -> float | None:
    try:
        return None if value is None else float(value)
    except ValueError:
        return None


def _parse(op: Op, response: httpx.Response) -> Any:
    if response.status_code in op.ok_statuses:
        return op.model.model_validate_json(response.content)
    problem = None
    if response.headers.get("content-type", "").startswith(("application/problem+json",)):
        try:
            problem = ProblemOut.model_validate_json(response.content)
        except ValueError:
            problem = None
    raise ProblemError(response.status_code, problem, response.text, response.headers)


def _headers(api_key: str | None) -> dict[str, str]:
    return {} if api_key is None else {"Authorization": f"Bearer {api_key}"}


class RoadheaderClient:
    """Blocking client of the v1 contract.

    Parameters
    ----------
    base_url
        Where the service runs, e.g. ``http://127.0.0.1:8000``.
    api_key
        Sent as ``Authorization: Bearer KEY`` when given.
    transport, timeout
        Passed to ``httpx.Client`` (timeout in seconds).
    client
        A ready ``httpx.Client`` to use instead (it is not closed by ``close``).
    """

    def __init__(
        self,
        base_url: str,
        api_key: str | None = None,
        *,
        transport: httpx.BaseTransport | None = None,
        timeout: float = DEFAULT_TIMEOUT_S,
        client: httpx.Client | None = None,
    ) -> None:
        self._owned = client is None
        self._client = client or httpx.Client(
            base_url=base_url, transport=transport, timeout=timeout
        )
        self._base_url = base_url.rstrip("/")
        self._headers = _headers(api_key)

    def _call(self, op: Op) -> Any:
        response = self._client.request(
            op.method,
            self._base_url + op.path,
            json=op.body,
            params=op.params,
            headers=self._headers,
        )
        return _parse(op, response)

    def plan(
        self, request: PlanRequestModel | Mapping[str, Any], planner: str = "optimal"
    ) -> PlanOut:
        """``POST /v1/plans``."""
        out: PlanOut = self._call(Ops.plan(request, planner))
        return out

    def compare(self, body: CompareRequestModel | Mapping[str, Any]) -> CompareOut:
        """``POST /v1/plans/compare``."""
        out: CompareOut = self._call(Ops.compare(body))
        return out

    def create_session(self, body: SessionCreateModel | Mapping[str, Any]) -> SessionCreatedOut:
        """``POST /v1/sessions``."""
        out: SessionCreatedOut = self._call(Ops.create_session(body))
        return out

    def get_session(self, session_id: str) -> SessionOut:
        """``GET /v1/sessions/{id}``."""
        out: SessionOut = self._call(Ops.get_session(session_id))
        return out

    def cancel_session(self, session_id: str) -> SessionOut:
        """``DELETE /v1/sessions/{id}``."""
        out: SessionOut = self._call(Ops.cancel_session(session_id))
        return out

    def send_measurement(
        self,
        session_id: str,
        sequence: int | MeasurementModel | Mapping[str, Any],
        pose: PoseModel | Mapping[str, float] | None = None,
        measured_at: datetime | None = None,
    ) -> MeasurementOut:
        """``POST /v1/sessions/{id}/measurements`` (a sequence and a pose, or a whole body)."""
        out: MeasurementOut = self._call(
            Ops.send_measurement(session_id, sequence, pose, measured_at)
        )
        return out

    def relocalise(
        self,
        session_id: str,
        sequence: int | RelocaliseModel | Mapping[str, Any],
        pose: PoseModel | Mapping[str, float] | None = None,
    ) -> MeasurementOut:
        """``POST /v1/sessions/{id}/relocalise`` (a sequence and a pose, or a whole body)."""
        out: MeasurementOut = self._call(Ops.relocalise(session_id, sequence, pose))
        return out

    def simulate(self, body: SimulationRequestModel | Mapping[str, Any]) -> SimulationOut:
        """``POST /v1/simulations``."""
        out: SimulationOut = self._call(Ops.simulate(body))
        return out

    def livez(self) -> LivezOut:
        out: LivezOut = self._call(Ops.livez())
        return out

    def readyz(self) -> ReadyzOut:
        """``GET /readyz`` (a 503 answer is returned too: its body says what is not ready)."""
        out: ReadyzOut = self._call(Ops.readyz())
        return out

    def close(self) -> None:
        if self._owned:
            self._client.close()

    def __enter__(self) -> RoadheaderClient:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class AsyncRoadheaderClient:
    """The async twin of ``RoadheaderClient`` (same parameters, with ``httpx.AsyncClient``)."""

    def __init__(
        self,
        base_url: str,
        api_key: str | None = None,
        *,
        transport: httpx.AsyncBaseTransport | None = None,
        timeout: float = DEFAULT_TIMEOUT_S,
        client: httpx.AsyncClient | None = None,
    ) -> None:
        self._owned = client is None
        self._client = client or httpx.AsyncClient(
            base_url=base_url, transport=transport, timeout=timeout
        )
        self._base_url = base_url.rstrip("/")
        self._headers = _headers(api_key)

    async def _call(self, op: Op) -> Any:
        response = await self._client.request(
            op.method,
            self._base_url + op.path,
            json=op.body,
            params=op.params,
            headers=self._headers,
        )
        return _parse(op, response)

    async def plan(
        self, request: PlanRequestModel | Mapping[str, Any], planner: str = "optimal"
    ) -> PlanOut:
        out: PlanOut = await self._call(Ops.plan(request, planner))
        return out

    async def compare(self, body: CompareRequestModel | Mapping[str, Any]) -> CompareOut:
        out: CompareOut = await self._call(Ops.compare(body))
        return out

    async def create_session(
        self, body: SessionCreateModel | Mapping[str, Any]
    ) -> SessionCreatedOut:
        out: SessionCreatedOut = await self._call(Ops.create_session(body))
        return out

    async def get_session(self, session_id: str) -> SessionOut:
        out: SessionOut = await self._call(Ops.get_session(session_id))
        return out

    async def cancel_session(self, session_id: str) -> SessionOut:
        out: SessionOut = await self._call(Ops.cancel_session(session_id))
        return out

    async def send_measurement(
        self,
        session_id: str,
        sequence: int | MeasurementModel | Mapping[str, Any],
        pose: PoseModel | Mapping[str, float] | None = None,
        measured_at: datetime | None = None,
    ) -> MeasurementOut:
        out: MeasurementOut = await self._call(
            Ops.send_measurement(session_id, sequence, pose, measured_at)
        )
        return out

    async def relocalise(
        self,
        session_id: str,
        sequence: int | RelocaliseModel | Mapping[str, Any],
        pose: PoseModel | Mapping[str, float] | None = None,
    ) -> MeasurementOut:
        out: MeasurementOut = await self._call(Ops.relocalise(session_id, sequence, pose))
        return out

    async def simulate(self, body: SimulationRequestModel | Mapping[str, Any]) -> SimulationOut:
        out: SimulationOut = await self._call(Ops.simulate(body))
        return out

    async def livez(self) -> LivezOut:
        out: LivezOut = await self._call(Ops.livez())
        return out

    async def readyz(self) -> ReadyzOut:
        out: ReadyzOut = await self._call(Ops.readyz())
        return out

    async def aclose(self) -> None:
        if self._owned:
            await self._client.aclose()

    async def __aenter__(self) -> AsyncRoadheaderClient:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()
