"""The OPC UA face over real TCP on 127.0.0.1 with asyncua's client, Basic256Sha256.

One service (HTTP on ``httpx.ASGITransport``, OPC UA beside it in the lifespan, one SQLite
ledger) is shared by the module. The oracle of the OPC UA commands is the HTTP path: the same
poses sent as ``POST /v1/sessions/{id}/measurements`` to a session opened with the same body
must get the same commands, bit for bit.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from asyncua import Client, ua
from asyncua.crypto import cert_gen
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from asyncua.ua.uaerrors import UaStatusCodeError
from cryptography.hazmat.primitives.serialization import Encoding
from cryptography.x509 import DNSName, UniformResourceIdentifier
from cryptography.x509.oid import ExtendedKeyUsageOID
from fastapi import FastAPI
from pydantic import ValidationError

from api.cli import main as cli_main
from api.client import AsyncRoadheaderClient
from api.main import create_app
from api.opcua.run import start_opcua
from api.opcua.security import security_policies
from api.opcua.server import APPLICATION_URI
from api.settings import Settings, SettingsError
from planner.model.vehicle import Vehicle
from planner.sim.plant import NoiseModel, Plant
from tests.api.conftest import (
    SESSION_BODY,
    STEP_S,
    WORKED_START,
    pose_json,
    running,
    settings_for,
    wait_ready,
)

pytestmark = pytest.mark.anyio

ROOT = Path(__file__).resolve().parents[2]
NS = "urn:roadheader-planner"
CLIENT_URI = "urn:roadheader-planner:test-client"
POSE = ("X_m", "Y_m", "Heading_deg")
WIRE = ("x_m", "y_m", "heading_deg")
"""The pose's variables and the wire pose's fields, in the same order."""
COMMAND = ("LeftWheel_rpm", "RightWheel_rpm", "V_m_per_step", "Turn_deg_per_step")
TEMPLATE = {k: v for k, v in SESSION_BODY.items() if k != "plan_request"} | {
    "plan_request": {k: v for k, v in SESSION_BODY["plan_request"].items() if k != "start"}
}
"""``SESSION_BODY`` without its start: what StartCorrection completes."""
RPM_TO_RAD_PER_STEP = 2.0 * math.pi / 60.0 * STEP_S


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _certificate(directory: Path, name: str, uri: str, use: Any) -> tuple[Path, Path]:
    """A self-signed application certificate (DER) and its key (PEM) for ``uri``."""
    key = cert_gen.generate_private_key()
    cert = cert_gen.generate_self_signed_app_certificate(
        key,
        name,
        {},
        [UniformResourceIdentifier(uri), DNSName(socket.gethostname())],
        extended=[use],
    )
    cert_path, key_path = directory / f"{name}.der", directory / f"{name}.pem"
    cert_path.write_bytes(cert.public_bytes(Encoding.DER))
    key_path.write_bytes(cert_gen.dump_private_key_as_pem(key))
    return cert_path, key_path


@dataclass
class Face:
    app: FastAPI
    http: AsyncRoadheaderClient
    settings: Settings
    client_cert: Path
    client_key: Path


@pytest.fixture(scope="module")
async def face(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Face]:
    directory = tmp_path_factory.mktemp("opcua")
    server_cert, server_key = _certificate(
        directory, "server", APPLICATION_URI, ExtendedKeyUsageOID.SERVER_AUTH
    )
    client_cert, client_key = _certificate(
        directory, "client", CLIENT_URI, ExtendedKeyUsageOID.CLIENT_AUTH
    )
    trusted = directory / "trusted"
    trusted.mkdir()
    (trusted / "client.der").write_bytes(client_cert.read_bytes())
    settings = settings_for(
        directory,
        opcua_trusted_clients_path=trusted,
        warm_steps=(20,),
        opcua_with_http=True,
        opcua_endpoint=f"opc.tcp://127.0.0.1:{_free_port()}/roadheader",
        opcua_machines=("rh1", "rh2"),
        opcua_session=TEMPLATE,
        opcua_certificate_path=server_cert,
        opcua_private_key_path=server_key,
    )
    app = create_app(settings)
    async with running(app) as http:
        await wait_ready(http)
        yield Face(app, http, settings, client_cert, client_key)


@asynccontextmanager
async def connect(face: Face, identity: tuple[Path, Path] | None = None) -> AsyncIterator[Client]:
    """A Basic256Sha256 (sign and encrypt) session of asyncua's client, with the trusted client
    certificate or ``identity`` (certificate, key)."""
    # a call or write is answered once its planning or tracking step is done, and asyncua's
    # server answers a connection's requests in turn: the health probe must wait as long
    client = Client(face.settings.opcua_endpoint, timeout=120, watchdog_intervall=120)
    client.application_uri = CLIENT_URI
    cert, key = identity or (face.client_cert, face.client_key)
    assert face.settings.opcua_certificate_path is not None
    await client.set_security(
        SecurityPolicyBasic256Sha256,
        certificate=str(cert),
        private_key=str(key),
        server_certificate=str(face.settings.opcua_certificate_path),
    )
    async with client:
        yield client


class Machine:
    """A client's view of ``Roadheaders/<name>`` by the documented string node ids."""

    def __init__(self, client: Client, idx: int, name: str) -> None:
        self.client, self.idx, self.name = client, idx, name

    def node(self, path: str) -> Any:
        return self.client.get_node(ua.NodeId(f"{self.name}.{path}", self.idx))

    async def call(self, method: str, *args: Any) -> Any:
        machine = self.client.get_node(ua.NodeId(self.name, self.idx))
        return await machine.call_method(ua.NodeId(f"{self.name}.{method}", self.idx), *args)

    async def write_pose(self, sequence: int, pose: dict[str, float]) -> list[ua.StatusCode]:
        """One Write of X_m, Y_m, Heading_deg and Sequence (last); the status of each."""
        nodes = [self.node(f"MeasuredPose.{n}") for n in (*POSE, "Sequence")]
        values = [ua.Variant(pose[k], ua.VariantType.Double) for k in WIRE]
        values.append(ua.Variant(sequence, ua.VariantType.UInt32))
        return await self.client.write_values(nodes, values, raise_on_partial_error=False)

    async def read(self, path: str) -> Any:
        return await self.node(path).read_value()


async def _machine(client: Client, name: str) -> Machine:
    return Machine(client, await client.get_namespace_index(NS), name)


class Commands:
    """A data-change subscription to a machine's Command: the latest values, and an event per
    new ``Command.Sequence``."""

    def __init__(self) -> None:
        self.values: dict[str, Any] = {}
        self.changed = asyncio.Condition()

    async def datachange_notification(self, node: Any, val: Any, data: Any) -> None:
        name = node.nodeid.Identifier.rsplit(".", 1)[-1]
        async with self.changed:
            self.values[name] = val
            self.changed.notify_all()

    async def until(self, sequence: int) -> dict[str, float]:
        async with self.changed:
            await asyncio.wait_for(
                self.changed.wait_for(lambda: self.values.get("Sequence") == sequence), 60
            )
            return {k: self.values[k] for k in COMMAND}


@asynccontextmanager
async def subscribed(client: Client, machine: Machine) -> AsyncIterator[Commands]:
    commands = Commands()
    sub = await client.create_subscription(10, commands)
    await sub.subscribe_data_change([machine.node(f"Command.{n}") for n in (*COMMAND, "Sequence")])
    try:
        yield commands
    finally:
        await sub.delete()


def _plant() -> Plant:
    start = np.array([WORKED_START["x_m"], WORKED_START["y_m"], math.radians(95.0)])
    return Plant(start, Vehicle(), NoiseModel(), seed=3)


async def _drive(
    machine: Machine, commands: Commands, plant: Plant, sequences: range
) -> list[tuple[dict[str, float], dict[str, float]]]:
    """Write the plant's measured pose per sequence, wait for the command by the subscription,
    drive the plant by its wheel speeds; the (pose, command) pairs."""
    steps = []
    for k in sequences:
        pose = pose_json(plant.measure())
        assert all(s.is_good() for s in await machine.write_pose(k, pose))
        command = await commands.until(k)
        steps.append((pose, command))
        plant.step(
            command["LeftWheel_rpm"] * RPM_TO_RAD_PER_STEP,
            command["RightWheel_rpm"] * RPM_TO_RAD_PER_STEP,
        )
    return steps


async def test_a_correction_over_opcua_is_the_http_session_and_survives_a_restart(
    face: Face,
) -> None:
    plant = _plant()
    async with connect(face) as client:
        rh1 = await _machine(client, "rh1")
        start = WORKED_START
        session_id = await rh1.call(
            "StartCorrection", start["x_m"], start["y_m"], start["heading_deg"]
        )
        assert session_id.startswith("ses-")
        assert await rh1.read("SessionId") == session_id
        assert await rh1.read("Status") == "executing"
        async with subscribed(client, rh1) as commands:
            steps = await _drive(rh1, commands, plant, range(1, 16))
            # a replayed sequence (the client missed the answer) is applied once
            pose, command = steps[-1]
            assert all(s.is_good() for s in await rh1.write_pose(15, pose))
            assert await commands.until(15) == command
            moved = {**pose, "x_m": pose["x_m"] + 0.5}
            refused = await rh1.write_pose(15, moved)
            assert refused[-1].value == ua.StatusCodes.BadSequenceNumberInvalid
            assert await rh1.read("LastFault") == "sequence-conflict: expected sequence 16, got 15"
    assert (await face.http.get_session(session_id)).next_sequence == 16

    # a restart of the OPC UA server: a new one, from the ledger and the bindings file (it
    # serves the module's later tests; the app's lifespan stops it)
    await face.app.state.opcua.stop()
    face.app.state.opcua = await start_opcua(face.app.state.sessions, face.settings)
    async with connect(face) as client:
        rh1 = await _machine(client, "rh1")
        assert await rh1.read("SessionId") == session_id
        assert await rh1.read("MeasuredPose.Sequence") == 15
        assert await rh1.read("Command.Sequence") == 15
        assert {n: await rh1.read(f"Command.{n}") for n in COMMAND} == command
        async with subscribed(client, rh1) as commands:
            steps += await _drive(rh1, commands, plant, range(16, 31))
        assert await rh1.read("Status") == "executing"
        # the commands drove the simulated machine from 1.2 m off back onto the line x = 2 m
        assert abs(plant.pose[0] - 2.0) < 0.3
        assert abs(plant.pose[2] - math.pi / 2) < math.radians(3.0)
        await rh1.call("Cancel")
        assert await rh1.read("Status") == "cancelled"
        assert [await rh1.read(f"Command.{n}") for n in COMMAND] == [0.0] * len(COMMAND)

    # the same session over HTTP: every pose as written, every answer as published
    session = await face.http.get_session(session_id)
    assert session.status == "cancelled"
    assert [h.sequence for h in session.history] == list(range(1, 31))
    for h, (pose, command) in zip(session.history, steps, strict=True):
        assert h.request.pose.model_dump() == pose
        assert _command(h.response) == command

    # the oracle: the same poses through the HTTP path, in a session with the same body
    created = await face.http.create_session(
        {**TEMPLATE, "plan_request": {**TEMPLATE["plan_request"], "start": WORKED_START}}
    )
    for k, (pose, command) in enumerate(steps, start=1):
        answer = await face.http.send_measurement(created.session_id, k, pose)
        assert _command(answer) == command, k


def _command(answer: Any) -> dict[str, float]:
    ws = answer.command.wheel_speeds
    return {
        "LeftWheel_rpm": ws.left_rpm,
        "RightWheel_rpm": ws.right_rpm,
        "V_m_per_step": answer.command.v_m_per_step,
        "Turn_deg_per_step": answer.command.turn_deg_per_step,
    }


UNECE = "http://www.opcfoundation.org/UA/units/un/cefact"
UNITS = {
    "MeasuredPose.X_m": (77 << 16 | 84 << 8 | 82, "m"),  # MTR
    "MeasuredPose.Y_m": (77 << 16 | 84 << 8 | 82, "m"),
    "MeasuredPose.Heading_deg": (68 << 8 | 68, "deg"),  # DD
    "MeasuredPose.Sequence": (67 << 16 | 54 << 8 | 50, "1"),  # C62
    "Command.LeftWheel_rpm": (82 << 16 | 80 << 8 | 77, "r/min"),  # RPM
    "Command.RightWheel_rpm": (82 << 16 | 80 << 8 | 77, "r/min"),
    "Command.V_m_per_step": (77 << 16 | 84 << 8 | 82, "m/step"),
    "Command.Turn_deg_per_step": (68 << 8 | 68, "deg/step"),
    "Command.Sequence": (67 << 16 | 54 << 8 | 50, "1"),
}
"""Every numeric variable of a machine with its unit: the UNECE code's bytes, big end first."""


async def _variables(node: Any) -> list[Any]:
    """Every variable below ``node`` (not the properties)."""
    found = []
    for child in await node.get_children(refs=ua.ObjectIds.HasComponent):
        if await child.read_node_class() == ua.NodeClass.Variable:
            found.append(child)
        found += await _variables(child)
    return found


async def test_the_address_space_carries_units_and_keeps_the_command_read_only(
    face: Face,
) -> None:
    async with connect(face) as client:
        idx = await client.get_namespace_index(NS)
        folder = await client.nodes.objects.get_child(f"{idx}:Roadheaders")
        names = {(await c.read_browse_name()).Name for c in await folder.get_children()}
        assert names == {"rh1", "rh2"}
        rh2 = Machine(client, idx, "rh2")
        numeric = {}
        for variable in await _variables(client.get_node(ua.NodeId("rh2", idx))):
            if await variable.read_data_type_as_variant_type() != ua.VariantType.String:
                numeric[variable.nodeid.Identifier.removeprefix("rh2.")] = variable
        assert set(numeric) == set(UNITS)
        for path, (unit_id, display) in UNITS.items():
            info = await (await numeric[path].get_child("0:EngineeringUnits")).read_value()
            assert (info.NamespaceUri, info.UnitId, info.DisplayName.Text) == (
                UNECE,
                unit_id,
                display,
            ), path
        denied = await client.write_values(
            [rh2.node("Command.LeftWheel_rpm")],
            [ua.Variant(5.0, ua.VariantType.Double)],
            raise_on_partial_error=False,
        )
        assert not denied[0].is_good()
        assert await rh2.read("Command.LeftWheel_rpm") == 0.0


async def test_a_client_without_security_is_refused(
    face: Face, monkeypatch: pytest.MonkeyPatch
) -> None:
    client = Client(face.settings.opcua_endpoint, timeout=30, watchdog_intervall=120)
    endpoints = await client.connect_and_get_server_endpoints()
    assert {e.SecurityPolicyUri.rsplit("#", 1)[-1] for e in endpoints} == {"Basic256Sha256"}
    assert {e.SecurityMode for e in endpoints} == {
        ua.MessageSecurityMode.Sign,
        ua.MessageSecurityMode.SignAndEncrypt,
    }
    # a client that skips the endpoint check and asks for a session over policy None
    monkeypatch.setattr(Client, "find_endpoint", staticmethod(lambda eps, *_: eps[0]))
    with pytest.raises(UaStatusCodeError) as refused:
        async with client:
            await client.nodes.objects.get_children()
    assert refused.value.code == ua.StatusCodes.BadSecurityPolicyRejected


async def test_a_client_whose_certificate_is_not_trusted_is_refused(
    face: Face, tmp_path: Path
) -> None:
    stranger = _certificate(tmp_path, "stranger", CLIENT_URI, ExtendedKeyUsageOID.CLIENT_AUTH)
    with pytest.raises(UaStatusCodeError) as refused:
        async with connect(face, stranger):
            pass
    assert refused.value.code == ua.StatusCodes.BadCertificateUntrusted


async def test_refusals_name_the_fault_and_relocalise_replans(face: Face) -> None:
    async with connect(face) as client:
        rh2 = await _machine(client, "rh2")
        # no session yet: the write is refused, and LastFault says why
        status = await rh2.write_pose(1, WORKED_START)
        assert status[-1].value == ua.StatusCodes.BadInvalidState
        assert (await rh2.read("LastFault")).startswith("session-not-found:")
        with pytest.raises(UaStatusCodeError) as refused:
            await rh2.call("StartCorrection", 0.8, 0.0, 4000.0)
        assert refused.value.code == ua.StatusCodes.BadOutOfRange
        assert (await rh2.read("LastFault")).startswith("invalid-input: Heading_deg:")
        session_id = await rh2.call("StartCorrection", 0.8, 0.0, 95.0)
        with pytest.raises(UaStatusCodeError) as open_session:
            await rh2.call("StartCorrection", 0.8, 0.0, 95.0)
        assert open_session.value.code == ua.StatusCodes.BadInvalidState
        assert session_id in await rh2.read("LastFault")
        await rh2.call("Relocalise", ua.Variant(1, ua.VariantType.UInt32), 0.9, 0.1, 94.0)
        assert await rh2.read("Command.Sequence") == 1
        assert await rh2.read("LastFault") == ""
        await rh2.call("Cancel")
    session = await face.http.get_session(session_id)
    assert [(h.sequence, h.kind) for h in session.history] == [(1, "relocalise")]
    assert session.history[0].response.replanned
    assert session.status == "cancelled"


def test_security_needs_a_certificate_or_an_explicit_insecure_setting(tmp_path: Path) -> None:
    with pytest.raises(SettingsError, match="ROADHEADER_OPCUA_ALLOW_INSECURE"):
        security_policies(settings_for(tmp_path))
    with pytest.raises(ValidationError, match="ROADHEADER_OPCUA_CERTIFICATE_PATH, or neither"):
        settings_for(tmp_path, opcua_private_key_path=tmp_path / "k.pem")
    with pytest.raises(ValidationError, match="ROADHEADER_OPCUA_ALLOW_INSECURE=true"):
        settings_for(tmp_path, opcua_with_http=True)  # beside HTTP: refused when the app is built
    assert security_policies(settings_for(tmp_path, opcua_allow_insecure=True)) == [
        ua.SecurityPolicyType.NoSecurity
    ]


def test_the_opcua_command_refuses_bad_settings_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("ROADHEADER_DATABASE_PATH", str(tmp_path / "db.sqlite3"))
    assert cli_main(["opcua"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ROADHEADER_OPCUA_CERTIFICATE_PATH" in err, err
    monkeypatch.setenv("ROADHEADER_OPCUA_SESSION", '{"plan_request": {"start": {}}}')
    monkeypatch.setenv("ROADHEADER_OPCUA_ALLOW_INSECURE", "true")
    assert cli_main(["opcua"]) == 2
    assert "plan_request.start" in capsys.readouterr().err
    assert cli_main(["opcua", "--endpoint", "http://x"]) == 2
    assert "opc.tcp://" in capsys.readouterr().err
    assert not (tmp_path / "db.sqlite3").exists()  # refused before the store opened
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        monkeypatch.setenv("ROADHEADER_OPCUA_SESSION", "{}")
        assert cli_main(["opcua", "--endpoint", f"opc.tcp://127.0.0.1:{port}/roadheader"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot listen on opc.tcp://127.0.0.1:{port}" in err, err


async def test_roadheader_opcua_serves_until_sigterm(tmp_path: Path) -> None:
    """The command as a real process: listening, a client without security (allowed here),
    and SIGTERM ends it with 0."""
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/roadheader"
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADHEADER_")}
    env.update(
        ROADHEADER_DATABASE_PATH=str(tmp_path / "roadheader.sqlite3"),
        ROADHEADER_SOLVER_WORKERS="1",
        ROADHEADER_WARM_STEPS="[]",  # no solver to build: the process is what is tested
        ROADHEADER_OPCUA_ALLOW_INSECURE="true",
        ROADHEADER_LOG_LEVEL="WARNING",
    )
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "api.cli", "opcua", "--endpoint", endpoint,
        cwd=ROOT, env=env, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        line = await asyncio.wait_for(proc.stdout.readline(), 120)
        assert line.decode().strip() == f"roadheader opcua: listening on {endpoint}"
        async with Client(endpoint, timeout=30, watchdog_intervall=120) as client:
            rh1 = await _machine(client, "rh1")
            assert await rh1.read("Status") == "idle"
        proc.send_signal(signal.SIGTERM)
        assert await asyncio.wait_for(proc.wait(), 60) == 0
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
