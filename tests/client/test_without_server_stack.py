"""The client distribution's package works without the server stack: ``roadheader_client``
imported in an interpreter where numpy, CasADi, shapely, FastAPI, uvicorn, ``planner`` and
``api`` cannot be imported drives a real server (a plan, a problem, a session with a
measurement), and the server's answers to it are those a plain JSON client gets."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.api.conftest import WORKED_START
from tests.api.live_server import ROOT, uvicorn_server

BLOCKED = (
    *("numpy", "casadi", "shapely", "scipy"),  # the numerical core's
    *("fastapi", "starlette", "uvicorn"),  # the service's
    *("planner", "api"),
)
"""Top-level modules the client must not need (the service's and the numerical core's)."""

CLIENT_RUN = r"""
import json, sys

BLOCKED = set(sys.argv[2].split(","))


class Blocked:
    # a meta-path finder ahead of every other: these imports fail as if nothing were installed
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked: the client must not need it")
        return None


sys.meta_path.insert(0, Blocked())

import asyncio

from roadheader_client import AsyncRoadheaderClient, ProblemError, RoadheaderClient
from roadheader_client.models import (
    FilterModel,
    LimitsModel,
    MeasurementModel,
    PlanRequestModel,
    PoseModel,
    SessionCreateModel,
)

base = sys.argv[1]
# the worked example's start as a surveyor gives it: bearing 355 deg is heading 95 deg
request = PlanRequestModel(start=PoseModel(x_m=0.8, y_m=0.0, bearing_deg=355.0))
out = {}
with RoadheaderClient(base) as client:
    plan = client.plan(request)
    out["plan"] = {"plan_id": plan.plan_id, "metrics": plan.metrics.model_dump()}
    try:
        client.plan({"start": request.start.model_dump(), "limits": {"max_steps": 0}})
    except ProblemError as exc:
        out["problem"] = {"status": exc.status, "kind": exc.kind, "fields": exc.fields}
    body = SessionCreateModel(
        plan_request=PlanRequestModel(
            start=PoseModel(x_m=0.8, y_m=0.0, heading_deg=95.0), limits=LimitsModel(max_steps=20)
        ),
        filter=FilterModel(kind="svd-ukf"),
    )
    created = client.create_session(body)
    fix = PoseModel(x_m=0.8, y_m=0.0, bearing_deg=355.0)
    first = client.send_measurement(created.session_id, MeasurementModel(sequence=1, pose=fix))
    session = client.get_session(created.session_id)
    out["session"] = {
        "session_id": created.session_id,
        "created": [created.status, created.next_sequence],
        "first": first.model_dump(mode="json"),
        "history": [h.response.model_dump(mode="json") for h in session.history],
        "next_sequence": session.next_sequence,
    }


async def alive():
    async with AsyncRoadheaderClient(base) as client:
        return (await client.livez()).status


out["livez"] = asyncio.run(alive())
out["loaded"] = sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)
import roadheader_client

out["package"] = roadheader_client.__file__
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with uvicorn_server(tmp_path_factory.mktemp("client-server")) as url:
        yield url


def _run_blocked_client(base: str, cwd: Path) -> dict[str, Any]:
    """``CLIENT_RUN`` in a fresh interpreter that finds only ``client/`` on its path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT / "client")
    done = subprocess.run(
        [sys.executable, "-c", CLIENT_RUN, base, ",".join(BLOCKED)],
        cwd=cwd,  # not the checkout: its api/ and planner/ are not on the path
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result: dict[str, Any] = json.loads(done.stdout)
    return result


def test_the_client_drives_a_server_with_the_server_stack_blocked(
    base_url: str, tmp_path: Path
) -> None:
    out = _run_blocked_client(base_url, tmp_path)
    assert out["loaded"] == []
    assert Path(out["package"]).is_relative_to(ROOT / "client" / "roadheader_client")
    assert out["livez"] == "alive"

    with httpx.Client(base_url=base_url, timeout=120.0) as http:
        # the model sent the bearing as the heading it is: the plan of the plain JSON request
        plain = http.post("/v1/plans", json={"start": WORKED_START})
        assert plain.status_code == 200
        assert out["plan"]["plan_id"] == plain.json()["plan_id"]
        assert out["plan"]["metrics"] == plain.json()["metrics"]
        assert out["plan"]["metrics"]["transition_steps"] > 0

        assert out["problem"] == {
            "status": 422,
            "kind": "invalid-input",
            "fields": ["limits.max_steps"],
        }

        s = out["session"]
        assert s["created"] == ["executing", 1]
        assert s["first"]["sequence"] == 1 and s["first"]["status"] == "executing"
        assert s["history"] == [s["first"]]
        assert s["next_sequence"] == 2
        stored = http.get(f"/v1/sessions/{s['session_id']}").json()
        assert stored["next_sequence"] == 2
        # the measurement's pose was sent by bearing and stored as its heading
        assert stored["history"][0]["request"]["pose"] == WORKED_START
        assert stored["history"][0]["response"] == s["first"]
