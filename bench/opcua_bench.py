"""OPC UA benchmark: one tracking step over OPC UA (Basic256Sha256) against the same step over HTTP.

Run from the repository root::

    .venv/bin/python bench/opcua_bench.py              # 60 steps each way
    .venv/bin/python bench/opcua_bench.py --steps 30

One service process (HTTP in-process on ``httpx.ASGITransport``, the OPC UA server beside it on
127.0.0.1, one SQLite ledger in a temporary directory, warm workers). The simulated machine
drives one session over OPC UA; the same poses then go to an HTTP session with the same body.
Prints the wall time per step (median, 95th percentile, worst) of each face: for OPC UA, from
the start of the Write of the pose and sequence to its answer (the step is in the ledger and
``Command`` holds it then); for HTTP, the ``POST .../measurements``.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from asyncua import Client, ua
from asyncua.crypto import cert_gen
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from cryptography.hazmat.primitives.serialization import Encoding
from cryptography.x509 import DNSName, UniformResourceIdentifier
from cryptography.x509.oid import ExtendedKeyUsageOID

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from api.client import AsyncRoadheaderClient
from api.main import create_app
from api.opcua.server import APPLICATION_URI
from api.settings import Settings
from planner.model.vehicle import Vehicle
from planner.sim.plant import NoiseModel, Plant

STEP_S = 300.0
START = {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}
TEMPLATE = {
    "plan_request": {"limits": {"max_steps": 20}},
    "filter": {"kind": "svd-ukf"},
    "horizon_steps": 1000,
}
CLIENT_URI = "urn:roadheader-planner:bench-client"


def _certificate(directory: Path, name: str, uri: str, use: object) -> tuple[Path, Path]:
    key = cert_gen.generate_private_key()
    cert = cert_gen.generate_self_signed_app_certificate(
        key, name, {}, [UniformResourceIdentifier(uri), DNSName(socket.gethostname())], [use]
    )
    cert_path, key_path = directory / f"{name}.der", directory / f"{name}.pem"
    cert_path.write_bytes(cert.public_bytes(Encoding.DER))
    key_path.write_bytes(cert_gen.dump_private_key_as_pem(key))
    return cert_path, key_path


def _summary(name: str, times_s: list[float]) -> str:
    ms = sorted(t * 1000.0 for t in times_s)
    p95 = ms[min(len(ms) - 1, math.ceil(0.95 * len(ms)) - 1)]
    return (
        f"{name:<8} {len(ms):>5} steps  median {statistics.median(ms):7.1f} ms  "
        f"p95 {p95:7.1f} ms  worst {ms[-1]:7.1f} ms"
    )


async def run(steps: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        server_cert, server_key = _certificate(
            directory, "server", APPLICATION_URI, ExtendedKeyUsageOID.SERVER_AUTH
        )
        client_cert, client_key = _certificate(
            directory, "client", CLIENT_URI, ExtendedKeyUsageOID.CLIENT_AUTH
        )
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        settings = Settings(
            database_path=directory / "bench.sqlite3",
            solver_workers=1,
            warm_steps=(20,),
            log_level="WARNING",
            solve_timeout_s=120.0,
            opcua_with_http=True,
            opcua_endpoint=f"opc.tcp://127.0.0.1:{port}/roadheader",
            opcua_session=TEMPLATE,
            opcua_certificate_path=server_cert,
            opcua_private_key_path=server_key,
        )
        app = create_app(settings)
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with AsyncRoadheaderClient("http://bench", None, transport=transport) as http:
                while (await http.readyz()).status != "ready":
                    await asyncio.sleep(0.1)
                client = Client(settings.opcua_endpoint, timeout=120, watchdog_intervall=120)
                client.application_uri = CLIENT_URI
                await client.set_security(
                    SecurityPolicyBasic256Sha256,
                    str(client_cert),
                    str(client_key),
                    server_certificate=str(server_cert),
                )
                poses, opcua_s = [], []
                async with client:
                    ns = await client.get_namespace_index("urn:roadheader-planner")
                    rh1 = client.get_node(ua.NodeId("rh1", ns))
                    await rh1.call_method(ua.NodeId("rh1.StartCorrection", ns), *START.values())
                    names = ("X_m", "Y_m", "Heading_deg", "Sequence")
                    pose_nodes = [
                        client.get_node(ua.NodeId(f"rh1.MeasuredPose.{n}", ns)) for n in names
                    ]
                    wheels = [
                        client.get_node(ua.NodeId(f"rh1.Command.{n}", ns))
                        for n in ("LeftWheel_rpm", "RightWheel_rpm")
                    ]
                    start = np.array([START["x_m"], START["y_m"], math.radians(95.0)])
                    plant = Plant(start, Vehicle(), NoiseModel(), seed=3)
                    for k in range(1, steps + 1):
                        z = plant.measure()
                        pose = [float(z[0]), float(z[1]), math.degrees(float(z[2]))]
                        values = [ua.Variant(v, ua.VariantType.Double) for v in pose]
                        values.append(ua.Variant(k, ua.VariantType.UInt32))
                        t0 = time.perf_counter()
                        await client.write_values(pose_nodes, values)
                        opcua_s.append(time.perf_counter() - t0)
                        left, right = await client.read_values(wheels)
                        rad_per_step = 2.0 * math.pi / 60.0 * STEP_S
                        plant.step(left * rad_per_step, right * rad_per_step)
                        poses.append(dict(zip(("x_m", "y_m", "heading_deg"), pose, strict=True)))
                body = {**TEMPLATE, "plan_request": {**TEMPLATE["plan_request"], "start": START}}
                created = await http.create_session(body)
                http_s = []
                for k, pose in enumerate(poses, start=1):
                    t0 = time.perf_counter()
                    await http.send_measurement(created.session_id, k, pose)
                    http_s.append(time.perf_counter() - t0)
    print(_summary("OPC UA", opcua_s))
    print(_summary("HTTP", http_s))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=60, help="measurements per face")
    asyncio.run(run(parser.parse_args().steps))


if __name__ == "__main__":
    main()
