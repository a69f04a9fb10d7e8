"""Fixtures of the HTTP service tests: apps on a temporary SQLite file, driven in-process.

``service(tmp_path, **settings)`` builds an app with ``create_app``, runs its lifespan (worker
processes start, the store opens) and yields an ``AsyncRoadheaderClient`` on
``httpx.ASGITransport``; tests that do not plan pass ``warm_steps=()`` so their worker starts in a
fraction of a second.
"""

from __future__ import annotations

import asyncio
import math
import os
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from api.client import AsyncRoadheaderClient
from api.main import create_app
from api.settings import Settings
from tests.common import PLAN_METRIC_KEYS
from tests.postgres import PostgresServer, find_bindir, postgres_server

WORKED_START = {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}
"""The worked example of docs/model.md: 1.2 m left of the line x = 2, 5 deg away from it."""

PLAN_BODY: dict[str, Any] = {"start": WORKED_START}

WIRE_METRIC_KEYS = PLAN_METRIC_KEYS | {"keep_out_clearance_m"}
"""Fields of a plan answer's ``metrics``: the contract's (issue 4) and the keep-out clearance
that issue 11 added (null without zones)."""

TRACKING_PLAN_REQUEST: dict[str, Any] = {"start": WORKED_START, "limits": {"max_steps": 20}}
"""The tracking scenarios' request (their plans keep a margin on the step and turn limits, which
the default 15 steps cannot fit from the worked example's start)."""

SESSION_BODY: dict[str, Any] = {
    "plan_request": TRACKING_PLAN_REQUEST,
    "filter": {"kind": "svd-ukf"},
    "horizon_steps": 30,
}
"""A tracking session of the worked example with the SVD-UKF, over 30 steps."""
STEP_S = 300.0  # the default step duration [s]

BEND_CENTRE_LINE: dict[str, Any] = {
    "start": {"x_m": 2.0, "y_m": -10.0},
    "heading_deg": 90.0,
    "elements": [
        {"kind": "line", "length_m": 15.0},
        {"kind": "arc", "length_m": 5.0 * math.pi, "radius_m": 30.0, "direction": "right"},
        {"kind": "line", "length_m": 40.0},
    ],
}
"""The worked example's line x = 2 m, from y = -10 m, bending right 30 deg on a 30 m radius at
its tangent point (2, 5) m (chainage 15 m, 5 m ahead of the worked start), then straight on at
a heading of 60 deg (the arc's centre is (32, 5) m; it ends at (32 - 15 sqrt 3, 20) m)."""
BEND_ROADWAY: dict[str, Any] = {"centre_line": BEND_CENTRE_LINE, "width_m": 5.0}
AWAY_ZONE: dict[str, Any] = {
    "name": "old working",
    "polygon": {
        "type": "Polygon",
        "coordinates": [[[-5.0, -4.0], [-3.0, -4.0], [-3.0, 4.0], [-5.0, 4.0], [-5.0, -4.0]]],
    },
}
"""A keep-out zone beside the worked example's corridor, 2.5 m beyond its left wall: clear of
every plan from the worked start, with or without the bend."""

BASE_URL = "http://roadheader.test"


@pytest.fixture(scope="session")
def anyio_backend() -> str:
    return "asyncio"


@asynccontextmanager
async def running(app: FastAPI, api_key: str | None = None) -> AsyncIterator[AsyncRoadheaderClient]:
    """Run ``app``'s lifespan and yield a client on it."""
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with AsyncRoadheaderClient(BASE_URL, api_key, transport=transport) as client:
            yield client


def settings_for(directory: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "database_path": directory / "roadheader.sqlite3",
        "solver_workers": 1,
        "log_level": "WARNING",
        # Deadlines are the edge's answer to a slow machine, and tests that are not about them
        # must pass on a loaded one (issue 8: make test at load 6): generous, unless a test sets
        # its own.
        "solve_timeout_s": 120.0,
        "simulate_timeout_s": 600.0,
        # and solver builds (a bend with zones is a minute of CPU) on the start-up budget
        "worker_start_timeout_s": 600.0,
    }
    values.update(overrides)
    return Settings(**values)


@asynccontextmanager
async def service(directory: Path, **overrides: Any) -> AsyncIterator[AsyncRoadheaderClient]:
    """A running app with ``settings_for(directory, **overrides)``; waits until it is ready."""
    app = create_app(settings_for(directory, **overrides))
    async with running(app, overrides.get("api_key")) as client:
        await wait_ready(client)
        yield client


async def wait_ready(client: AsyncRoadheaderClient, timeout_s: float = 240.0) -> None:
    """Poll /readyz until a warm worker is up (generous: warm-ups are slow on a loaded machine)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while (await client.readyz()).status != "ready":
        if asyncio.get_running_loop().time() > deadline:
            raise TimeoutError("the service did not become ready")
        await asyncio.sleep(0.05)


def raw(client: AsyncRoadheaderClient) -> httpx.AsyncClient:
    """The client's httpx client, to send what the typed client would not."""
    return client._client


def wheel_rad_per_step(command: Any, step_duration_s: float) -> tuple[float, float]:
    """A measurement answer's wheel speeds back in rad/step (what the plant takes)."""
    ws = command.wheel_speeds
    return ws.left_rad_s * step_duration_s, ws.right_rad_s * step_duration_s


def pose_json(z: Any) -> dict[str, float]:
    """A plant pose (x, y, theta [rad]) as a wire pose."""
    return {"x_m": float(z[0]), "y_m": float(z[1]), "heading_deg": math.degrees(float(z[2]))}


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """One real PostgreSQL server for the whole run (``tests/postgres.py``); tests take a ledger
    of their own on it with ``postgres.fresh_ledger_url()``. Without the binaries: skipped
    locally, a failure in CI (env ``CI`` or ``ROADHEADER_REQUIRE_POSTGRES`` set, as ``.ci/run``
    does)."""
    bindir = find_bindir()
    if bindir is None:
        message = (
            "PostgreSQL is not installed (initdb, pg_ctl): "
            "apt-get install -y --no-install-recommends postgresql"
        )
        if os.environ.get("CI") or os.environ.get("ROADHEADER_REQUIRE_POSTGRES"):
            pytest.fail(message)
        pytest.skip(message)
    with postgres_server(bindir) as server:
        yield server
