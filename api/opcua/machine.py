"""One machine of the OPC UA face: its session, driven through the HTTP service's session code.

Every action goes through ``api.sessions.SessionService``, the object behind the HTTP routes:
``StartCorrection`` is ``create`` (``POST /v1/sessions``), a new ``MeasuredPose.Sequence`` is
``measure`` (``POST .../measurements``), ``Relocalise`` is ``relocalise``, ``Cancel`` is
``cancel`` (``DELETE``). The session is therefore in the same ledger, with the same sequence
rule (an identical retry is answered from the ledger and applied once) and visible at
``GET /v1/sessions/{id}``. The machine's variables only mirror the latest answer; a restarted
server rebuilds them from the ledger (``restore``).
"""

from __future__ import annotations

import asyncio
import copy
import math
from typing import Any

from asyncua import ua
from asyncua.common.node import Node
from asyncua.server.server import Server
from asyncua.ua.status_codes import StatusCodes
from pydantic import ValidationError

from api.opcua.bindings import Bindings
from api.opcua.faults import Refusal, refusal
from api.opcua.nodes import COMMAND_FIELDS, MachineNodes
from api.schemas import (
    MeasurementModel,
    MeasurementOut,
    RelocaliseModel,
    SessionCreateModel,
)
from api.sessions import SessionService, StoredAnswer
from api.settings import SettingsError
from api.store import CANCELLED, CLOSED_STATUSES, SessionNotFound

ZERO_COMMAND = dict.fromkeys((name for name, _ in COMMAND_FIELDS), 0.0)


def session_template(template: dict[str, Any]) -> dict[str, Any]:
    """``opcua_session`` checked: a session body without ``plan_request.start`` that validates
    once a start is added (raises SettingsError naming the field)."""
    if "start" in template.get("plan_request", {}):
        raise SettingsError(
            "invalid settings: ROADHEADER_OPCUA_SESSION (plan_request.start): "
            "leave it out, StartCorrection gives the start"
        )
    try:
        SessionCreateModel.model_validate(session_body(template, 0.0, 0.0, 90.0))
    except ValidationError as exc:
        err = exc.errors()[0]
        name = ".".join(str(p) for p in err["loc"])
        raise SettingsError(
            f"invalid settings: ROADHEADER_OPCUA_SESSION ({name}): {err['msg']}"
        ) from None
    return template


def session_body(template: dict[str, Any], x_m: float, y_m: float, heading_deg: float) -> Any:
    """The ``POST /v1/sessions`` body of a correction from (x [m], y [m], heading [deg])."""
    body = copy.deepcopy(template)
    request = body.setdefault("plan_request", {})
    request["start"] = {"x_m": x_m, "y_m": y_m, "heading_deg": heading_deg}
    return body


def _measurement(sequence: int, pose: tuple[float, float, float]) -> dict[str, Any]:
    return {
        "sequence": sequence,
        "pose": dict(zip(("x_m", "y_m", "heading_deg"), pose, strict=True)),
    }


class Machine:
    """A machine's variables and its session."""

    def __init__(
        self,
        server: Server,
        nodes: MachineNodes,
        sessions: SessionService,
        bindings: Bindings,
        template: dict[str, Any],
    ) -> None:
        self.server = server
        self.nodes = nodes
        self.sessions = sessions
        self.bindings = bindings
        self.template = template
        self.session_id: str | None = None
        self.command_sequence = 0
        self._lock = asyncio.Lock()

    @property
    def name(self) -> str:
        return self.nodes.name

    # --- the variables ---------------------------------------------------------------------

    async def _write(self, node: Node, value: Any, variant: ua.VariantType) -> None:
        # straight into the address space: subscriptions see it, no client write is triggered
        await self.server.write_attribute_value(
            node.nodeid, ua.DataValue(ua.Variant(value, variant))
        )

    async def _text(self, node: Node, value: str) -> None:
        await self._write(node, value, ua.VariantType.String)

    async def _fault(self, text: str) -> None:
        await self._text(self.nodes.last_fault, text)

    async def _command(self, values: dict[str, float], sequence: int, status: str) -> None:
        """Publish a command: its values and the status first, ``Sequence`` last, so that a
        subscriber that waits for the sequence has the values with it."""
        for name, value in values.items():
            await self._write(self.nodes.command[name], value, ua.VariantType.Double)
        await self._text(self.nodes.status, status)
        await self._write(self.nodes.command["Sequence"], sequence, ua.VariantType.UInt32)
        self.command_sequence = sequence

    async def _answer(self, answer: MeasurementOut) -> None:
        ws = answer.command.wheel_speeds
        values = {
            "LeftWheel_rpm": ws.left_rpm,
            "RightWheel_rpm": ws.right_rpm,
            "V_m_per_step": answer.command.v_m_per_step,
            "Turn_deg_per_step": answer.command.turn_deg_per_step,
        }
        await self._fault("; ".join(f"{f.kind}: {f.detail}" for f in answer.faults))
        await self._command(values, answer.sequence, answer.status)

    def _pose(self) -> tuple[float, float, float]:
        def value(name: str) -> float:
            variant = self.server.read_attribute_value(self.nodes.pose[name].nodeid).Value
            return float(variant.Value) if variant is not None else math.nan

        return value("X_m"), value("Y_m"), value("Heading_deg")

    # --- actions (each raises Refusal, with LastFault set) ----------------------------------

    async def refused(self, exc: Exception) -> Refusal:
        """The refusal of ``exc``, said in ``LastFault``."""
        r = refusal(exc)
        await self._fault(r.fault)
        return r

    def _session(self) -> str:
        if self.session_id is None:
            raise Refusal(
                StatusCodes.BadInvalidState,
                f"session-not-found: machine {self.name!r} has no session; call StartCorrection",
            )
        return self.session_id

    async def _refuse_if_open(self) -> None:
        """Refuse a new correction while the machine's session is open (in the ledger: it may
        have been closed over HTTP)."""
        if self.session_id is None:
            return
        record = await asyncio.to_thread(self.sessions.store.get, self.session_id)
        if record is not None and record.status not in CLOSED_STATUSES:
            raise Refusal(
                StatusCodes.BadInvalidState,
                f"session-open: machine {self.name!r} runs session {self.session_id} "
                f"({record.status}); call Cancel first",
            )

    async def start_correction(self, x_m: float, y_m: float, heading_deg: float) -> str:
        """Plan and open a session from the pose; bind it to the machine; its id."""
        async with self._lock:
            try:
                await self._refuse_if_open()
                body = SessionCreateModel.model_validate(
                    session_body(self.template, x_m, y_m, heading_deg)
                )
                created = await self.sessions.create(body)
                await asyncio.to_thread(self.bindings.bind, self.name, created.session_id)
            except Exception as exc:
                raise await self.refused(exc) from exc
            self.session_id = created.session_id
            await self._text(self.nodes.session_id, created.session_id)
            await self._write(self.nodes.pose["Sequence"], 0, ua.VariantType.UInt32)
            await self._fault("")
            await self._command(ZERO_COMMAND, 0, created.status)
            return created.session_id

    async def measure(self, sequence: int) -> None:
        """One tracking step with the pose in ``MeasuredPose`` (after a client wrote
        ``MeasuredPose.Sequence``)."""
        await self._entry(sequence, self._pose(), relocalise=False)

    async def relocalise(self, sequence: int, pose: tuple[float, float, float]) -> None:
        """Re-initialise the filter at a known pose and replan (the ``Relocalise`` method)."""
        await self._entry(sequence, pose, relocalise=True)

    async def _entry(
        self, sequence: int, pose: tuple[float, float, float], relocalise: bool
    ) -> None:
        async with self._lock:
            try:
                session_id = self._session()
                data = _measurement(sequence, pose)
                if relocalise:
                    answer = await self.sessions.relocalise(
                        session_id, RelocaliseModel.model_validate(data)
                    )
                else:
                    answer = await self.sessions.measure(
                        session_id, MeasurementModel.model_validate(data)
                    )
            except Exception as exc:
                raise await self.refused(exc) from exc
            if isinstance(answer, StoredAnswer):  # a retry: applied once, answered again
                answer = MeasurementOut.model_validate_json(answer.json)
                if answer.sequence < self.command_sequence:
                    return  # an older answer than the one shown: leave the newer in place
            await self._answer(answer)

    async def cancel(self) -> None:
        """Cancel the session (``DELETE /v1/sessions/{id}``): the Command drops to zero."""
        async with self._lock:
            try:
                out = await self.sessions.cancel(self._session())
            except Exception as exc:
                raise await self.refused(exc) from exc
            values = ZERO_COMMAND if out.status == CANCELLED else None
            if values is not None:
                await self._command(values, self.command_sequence, out.status)

    # --- after a restart ------------------------------------------------------------------

    async def restore(self) -> None:
        """The variables of the machine's session as the ledger has it (nothing if unbound)."""
        session_id = self.bindings.get(self.name)
        if session_id is None:
            return
        store = self.sessions.store
        record = await asyncio.to_thread(store.get, session_id)
        if record is None:
            await self.refused(SessionNotFound(session_id))
            return
        self.session_id = session_id
        await self._text(self.nodes.session_id, session_id)
        last = record.next_sequence - 1
        stored = await asyncio.to_thread(store.get_measurement, session_id, last) if last else None
        if stored is None:
            await self._command(ZERO_COMMAND, 0, record.status)
            return
        request = MeasurementModel.model_validate_json(stored.request_json)
        for name, value in zip(
            ("X_m", "Y_m", "Heading_deg"),
            (request.pose.x_m, request.pose.y_m, request.pose.heading_deg),
            strict=True,
        ):
            await self._write(self.nodes.pose[name], value, ua.VariantType.Double)
        await self._write(self.nodes.pose["Sequence"], last, ua.VariantType.UInt32)
        await self._answer(MeasurementOut.model_validate_json(stored.response_json))
        if record.status == CANCELLED:
            await self._command(ZERO_COMMAND, last, record.status)
