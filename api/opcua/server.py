"""The OPC UA server: asyncua's ``Server`` with one ``Machine`` per configured name.

``OpcUaFace(sessions, settings)`` builds it over the HTTP service's ``SessionService``; ``start()``
adds the address space (``api.opcua.nodes``), restores each machine from the ledger and listens;
``stop()`` closes it. It runs on the caller's event loop: beside uvicorn in the HTTP service's
lifespan (``opcua_with_http``), or alone under ``roadheader opcua``.

A client's write of ``MeasuredPose.Sequence`` runs the tracking step in asyncua's post-write
callback, so the write's answer comes after the step is in the ledger and ``Command`` shows its
answer; a refused step turns that write's status bad (``api.opcua.faults``) and says why in
``LastFault``.
"""

from __future__ import annotations

import logging
import socket
from typing import Any
from urllib.parse import urlparse

from asyncua import ua
from asyncua.common.callback import CallbackService, CallbackType, ServerItemCallback
from asyncua.server.server import Server
from asyncua.ua.attribute_ids import AttributeIds
from asyncua.ua.status_codes import StatusCodes

from api.opcua.bindings import Bindings, bindings_path
from api.opcua.faults import Refusal
from api.opcua.machine import Machine, session_template
from api.opcua.nodes import NAMESPACE, Method, add_machine, add_roadheaders, status
from api.opcua.security import (
    refuse_sessions_without_security,
    security_policies,
    trust_only,
)
from api.sessions import SessionService
from api.settings import Settings

log = logging.getLogger("api.opcua")

APPLICATION_URI = NAMESPACE + ":server"
"""The server's application URI (a certificate for it names this URI)."""

POSE = ("X_m", "Y_m", "Heading_deg")
NUMBERS = {
    ua.VariantType.Double,
    ua.VariantType.Float,
    ua.VariantType.Int16,
    ua.VariantType.Int32,
    ua.VariantType.Int64,
    ua.VariantType.UInt16,
    ua.VariantType.UInt32,
    ua.VariantType.UInt64,
}
INTEGERS = NUMBERS - {ua.VariantType.Double, ua.VariantType.Float}


def check_settings(settings: Settings) -> None:
    """Raise SettingsError for OPC UA settings the server could not start with."""
    security_policies(settings)
    session_template(settings.opcua_session)


def _number(arg: ua.Variant, name: str, integer: bool = False) -> Any:
    allowed = INTEGERS if integer else NUMBERS
    if arg.VariantType not in allowed:
        kind = "an unsigned integer" if integer else "a Double"
        raise Refusal(
            StatusCodes.BadTypeMismatch,
            f"invalid-input: {name}: must be {kind}, got {arg.VariantType.name}",
        )
    return int(arg.Value) if integer else float(arg.Value)


class ListenFailed(Exception):
    """The server could not listen on its endpoint (the message says why)."""


def _check_port(endpoint: str) -> None:
    """Raise ListenFailed if the endpoint's address cannot be bound now (as asyncio binds it)."""
    url = urlparse(endpoint)
    host, port = url.hostname or "0.0.0.0", url.port or 4840
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise ListenFailed(f"cannot listen on {endpoint}: {exc.strerror or exc}") from exc


class OpcUaFace:
    """The tracking sessions of ``sessions`` over OPC UA (see the module docstring)."""

    def __init__(self, sessions: SessionService, settings: Settings) -> None:
        self.sessions = sessions
        self.settings = settings
        self.policies = security_policies(settings)
        self.template = session_template(settings.opcua_session)
        self.bindings = Bindings(bindings_path(settings))
        self.machines: dict[str, Machine] = {}
        self._by_sequence: dict[ua.NodeId, Machine] = {}
        self.server: Server | None = None

    @property
    def endpoint(self) -> str:
        return self.settings.opcua_endpoint

    async def start(self) -> None:
        """Build the address space, restore the machines from the ledger, and listen."""
        _check_port(self.endpoint)  # seconds before asyncua's own bind, after its address space
        server = Server()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("roadheader-planner")
        await server.set_application_uri(APPLICATION_URI)
        server.set_security_policy(self.policies)
        if ua.SecurityPolicyType.NoSecurity not in self.policies:
            refuse_sessions_without_security(server)
        if self.settings.opcua_trusted_clients_path is not None:
            await trust_only(server, self.settings.opcua_trusted_clients_path)
        s = self.settings
        if s.opcua_certificate_path is not None and s.opcua_private_key_path is not None:
            await server.load_certificate(str(s.opcua_certificate_path))
            await server.load_private_key(str(s.opcua_private_key_path))
        idx, folder = await add_roadheaders(server)
        for name in s.opcua_machines:
            nodes = await add_machine(server, idx, folder, name, *self._methods(name))
            machine = Machine(server, nodes, self.sessions, self.bindings, self.template)
            self.machines[name] = machine
            self._by_sequence[nodes.pose["Sequence"].nodeid] = machine
            await machine.restore()
        server.subscribe_server_callback(CallbackType.PostWrite, self._after_write)
        try:
            await server.start()
        except OSError as exc:  # the port is taken, or the address is not this host's
            raise ListenFailed(f"cannot listen on {self.endpoint}: {exc.strerror or exc}") from exc
        self.server = server
        log.info(
            "OPC UA server listening",
            extra={"endpoint": self.endpoint, "machines": list(s.opcua_machines)},
        )

    async def stop(self) -> None:
        if self.server is not None:
            await self.server.stop()
            self.server = None
            log.info("OPC UA server stopped")

    async def _after_write(self, event: ServerItemCallback, _: CallbackService) -> None:
        """Run the tracking step of every ``MeasuredPose.Sequence`` a client wrote."""
        if not event.is_external:
            return
        params: ua.WriteParameters = event.request_params
        results: list[ua.StatusCode] = event.response_params
        for i, item in enumerate(params.NodesToWrite):
            machine = self._by_sequence.get(item.NodeId)
            if machine is None or item.AttributeId != AttributeIds.Value:
                continue
            if not results[i].is_good():
                continue
            try:
                await machine.measure(int(item.Value.Value.Value))
            except Refusal as exc:
                results[i] = exc.status_code()  # the write's answer says it was refused

    def _methods(self, name: str) -> tuple[Method, Method, Method]:
        """``StartCorrection``, ``Relocalise`` and ``Cancel`` of machine ``name``."""

        async def start_correction(_: ua.NodeId, *args: ua.Variant) -> Any:
            x, y, h = (_number(a, n) for a, n in zip(args, POSE, strict=True))
            return [ua.Variant(await self.machines[name].start_correction(x, y, h))]

        async def relocalise(_: ua.NodeId, *args: ua.Variant) -> Any:
            sequence = _number(args[0], "Sequence", integer=True)
            x, y, h = (_number(a, n) for a, n in zip(args[1:], POSE, strict=True))
            await self.machines[name].relocalise(sequence, (x, y, h))
            return []

        async def cancel(_: ua.NodeId, *args: ua.Variant) -> Any:
            await self.machines[name].cancel()
            return []

        return (
            self._refusing(name, start_correction, 3),
            self._refusing(name, relocalise, 4),
            self._refusing(name, cancel, 0),
        )

    def _refusing(self, machine: str, method: Any, inputs: int) -> Any:
        """``method`` with a refusal answered as its status code and said in ``LastFault``."""

        async def call(parent: ua.NodeId, *args: ua.Variant) -> Any:
            if len(args) != inputs:
                missing = len(args) < inputs
                code = (
                    StatusCodes.BadArgumentsMissing if missing else StatusCodes.BadTooManyArguments
                )
                return status(code)
            try:
                return await method(parent, *args)
            except Refusal as exc:
                await self.machines[machine].refused(exc)
                return exc.status_code()

        return call
