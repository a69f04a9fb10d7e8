"""A client generated from the served schema drives the real service.

``openapi-python-client`` generates a Python package from the ``/openapi.json`` of a real uvicorn
(an API key set, so the /v1 operations require it), without a warning, into a temporary
directory; the test imports it and plans, opens a tracking session and sends three measurements
with its typed functions and models, authenticated with the generated ``AuthenticatedClient``
(the bearer scheme). Every answer parses into the generated model with nothing left over
(``additional_properties`` empty: the schema declares every field the service sends) and
serialises back to the JSON that was sent; the declared headers are there; without the key the
same function gets the 401 problem, and the health operations (HEAD too) need no key.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import httpx
import pytest
from openapi_spec_validator import validate

from tests.api.conftest import WORKED_START
from tests.api.live_server import uvicorn_server

pytestmark = pytest.mark.slow

KEY = "gen-client-key"
PACKAGE = "roadheader_generated_client"
CONFIG = f"package_name_override: {PACKAGE}\nproject_name_override: roadheader-generated-client\n"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    directory = tmp_path_factory.mktemp("generated-client-server")
    with uvicorn_server(directory, api_key=KEY, warm_steps="[15,20]") as base:
        yield base


@pytest.fixture(scope="module")
def generated(server: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ModuleType]:
    """The package openapi-python-client generates from the served schema, imported."""
    directory = tmp_path_factory.mktemp("generated-client")
    schema = httpx.get(f"{server}/openapi.json", timeout=30.0).raise_for_status().json()
    validate(schema)
    (directory / "schema.json").write_text(json.dumps(schema))
    (directory / "config.yaml").write_text(CONFIG)
    # its post-generation hooks run ruff, the one this environment has
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "openapi_python_client",
            "generate",
            "--path",
            str(directory / "schema.json"),
            "--config",
            str(directory / "config.yaml"),
            "--output-path",
            str(directory / "client"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=False,
    )
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "warning" not in output.lower(), output
    sys.path.insert(0, str(directory / "client"))
    try:
        yield importlib.import_module(PACKAGE)
    finally:
        sys.path.remove(str(directory / "client"))
        for name in [n for n in sys.modules if n == PACKAGE or n.startswith(PACKAGE + ".")]:
            del sys.modules[name]


def module(generated: ModuleType, name: str) -> Any:
    return importlib.import_module(f"{generated.__name__}.{name}")


def _no_leftovers(model: Any) -> None:
    """No field of the answer, at any depth, that the schema does not declare."""
    leftovers = getattr(model, "additional_properties", None)
    if leftovers is not None:
        assert leftovers == {}, f"{type(model).__name__} has undeclared fields {set(leftovers)}"
    for field in type(model).__attrs_attrs__:
        value = getattr(model, field.name)
        for item in value if isinstance(value, list) else [value]:
            if hasattr(item, "to_dict"):
                _no_leftovers(item)


def _parsed(answer: Any, status: int, model: type) -> Any:
    assert answer.status_code == status, answer.content[:2000]
    assert isinstance(answer.parsed, model), type(answer.parsed)
    assert answer.parsed.to_dict() == json.loads(answer.content)  # nothing lost either way
    _no_leftovers(answer.parsed)
    assert answer.headers["x-request-id"]
    return answer.parsed


def test_a_generated_client_plans_and_tracks_a_session(generated: ModuleType, server: str) -> None:
    models = module(generated, "models")
    create_plan = module(generated, "api.plans.create_plan")
    create_session = module(generated, "api.sessions.create_session")
    send_measurement = module(generated, "api.sessions.send_measurement")
    get_session = module(generated, "api.sessions.get_session")
    timeout = httpx.Timeout(180.0)
    keyed = generated.AuthenticatedClient(base_url=server, token=KEY, timeout=timeout)
    start = models.HeadingPoseModel(**WORKED_START)  # a pose is a heading or a bearing form

    with keyed:
        # a plan
        answer = create_plan.sync_detailed(client=keyed, body=models.PlanRequestModel(start=start))
        plan = _parsed(answer, 200, models.PlanOut)
        assert plan.metrics.transition_steps == len(
            [s for s in plan.steps if s.section.value == "transition"]
        )
        direct = httpx.post(
            f"{server}/v1/plans",
            json={"start": WORKED_START},
            timeout=timeout,
            headers={"X-API-Key": KEY},
        )
        assert plan.plan_id == direct.json()["plan_id"]  # the same request, as the schema says

        # a session, created: 201 with its Location
        body = models.SessionCreateModel(
            plan_request=models.PlanRequestModel(
                start=start, limits=models.LimitsModel(max_steps=20)
            )
        )
        answer = create_session.sync_detailed(client=keyed, body=body)
        created = _parsed(answer, 201, models.SessionCreatedOut)
        assert answer.headers["location"] == f"/v1/sessions/{created.session_id}"
        assert created.next_sequence == 1

        # three measurements: the start, then the poses the plan goes through (as bearings)
        poses = [start] + [
            models.BearingPoseModel(x_m=s.pose.x_m, y_m=s.pose.y_m, bearing_deg=s.pose.bearing_deg)
            for s in created.plan.steps[:2]
        ]
        for sequence, pose in enumerate(poses, start=1):
            answer = send_measurement.sync_detailed(
                created.session_id,
                client=keyed,
                body=models.MeasurementModel(sequence=sequence, pose=pose),
            )
            out = _parsed(answer, 200, models.MeasurementOut)
            assert out.sequence == sequence
            assert out.measurement.accepted, out.measurement.to_dict()

        session = _parsed(
            get_session.sync_detailed(created.session_id, client=keyed), 200, models.SessionOut
        )
        assert session.next_sequence == 4
        assert [m.sequence for m in session.history] == [1, 2, 3]

    # without the key: the problem the schema declares, parsed as one
    anonymous = generated.Client(base_url=server, timeout=timeout)
    with anonymous:
        refused = create_plan.sync_detailed(
            client=anonymous, body=models.PlanRequestModel(start=start)
        )
        problem = _parsed(refused, 401, models.ProblemOut)
        assert problem.type_.endswith("/unauthorized")
        assert refused.headers["www-authenticate"] == "Bearer"
        # health needs no key; HEAD answers the status alone
        livez = module(generated, "api.health.livez")
        head_readyz = module(generated, "api.health.head_readyz")
        assert (
            _parsed(livez.sync_detailed(client=anonymous), 200, models.LivezOut).status == "alive"
        )
        head = head_readyz.sync_detailed(client=anonymous)
        assert head.status_code == 200 and head.content == b""
    # HEAD through uvicorn: the GET's status and length, no body
    for path in ("/livez", "/readyz"):
        get, head = httpx.get(f"{server}{path}"), httpx.head(f"{server}{path}")
        assert head.status_code == get.status_code == 200, path
        assert head.content == b"", path
        assert int(head.headers["content-length"]) == len(get.content), path
