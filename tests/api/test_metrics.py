"""``GET /metrics`` without noise, read with prometheus-client's own parser.

No ``*_created`` series; no label value with whitespace (a session start is ``session_start``);
a 413 (answered before the routing) and a redirect (``/viewer/`` to ``/viewer``) are counted
under their route template, an unknown path under ``unmatched``; the worker replacements are a
counter, exposed from zero for every lane and reason before the first one, and counted when a
worker dies.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from pathlib import Path

import pytest
from prometheus_client.parser import text_string_to_metric_families
from prometheus_client.samples import Sample

from api.main import create_app
from api.routes_health import REPLACEMENT_REASONS
from api.workers import WorkerPool
from tests.api.conftest import (
    PLAN_BODY,
    TRACKING_PLAN_REQUEST,
    raw,
    running,
    settings_for,
    wait_ready,
)

pytestmark = pytest.mark.anyio

LIMIT_BYTES = 4096


def samples(text: str) -> list[Sample]:
    return [s for family in text_string_to_metric_families(text) for s in family.samples]


def count(text: str, name: str, **labels: str) -> float:
    """The value of the one sample ``name`` with ``labels`` (among others), 0 if none."""
    found = [
        s.value
        for s in samples(text)
        if s.name == name and all(s.labels.get(k) == v for k, v in labels.items())
    ]
    assert len(found) <= 1, (name, labels, found)
    return found[0] if found else 0.0


async def test_metrics_have_no_created_series_and_no_spaces_in_labels(tmp_path: Path) -> None:
    app = create_app(settings_for(tmp_path, warm_steps=(20,), max_body_bytes=LIMIT_BYTES))
    async with running(app) as client:
        await wait_ready(client)
        http = raw(client)
        created = await http.post("/v1/sessions", json={"plan_request": TRACKING_PLAN_REQUEST})
        assert created.status_code == 201
        assert (await http.post("/v1/plans", json=PLAN_BODY)).status_code == 200
        text = (await http.get("/metrics")).text

    assert "_created" not in text
    families = {f.name: f for f in text_string_to_metric_families(text)}
    assert not [name for name in families if name.endswith("_created")]
    for sample in samples(text):
        for key, value in sample.labels.items():
            assert value.split() == [value], (sample.name, key, value)  # no whitespace
    jobs = "roadheader_solver_job_duration_seconds_count"
    assert count(text, jobs, kind="session_start", outcome="ok") == 1
    assert count(text, jobs, kind="plan", outcome="ok") == 1


async def test_413s_and_redirects_are_counted_under_their_route(tmp_path: Path) -> None:
    app = create_app(settings_for(tmp_path, warm_steps=(), max_body_bytes=LIMIT_BYTES))
    async with running(app) as client:
        await wait_ready(client)
        http = raw(client)
        big = b'{"start": {}, "padding": "' + b"x" * LIMIT_BYTES + b'"}'
        headers = {"content-type": "application/json"}
        for _ in range(2):
            too_large = await http.post("/v1/plans", content=big, headers=headers)
            assert too_large.status_code == 413
        assert (await http.post("/v1/sessions", content=big, headers=headers)).status_code == 413
        redirect = await http.get("/viewer/")
        assert redirect.status_code in (307, 308)
        status = str(redirect.status_code)
        assert (await http.get("/no/such/thing")).status_code == 404
        text = (await http.get("/metrics")).text

    requests = "roadheader_http_requests_total"
    assert count(text, requests, method="POST", route="/v1/plans", status="413") == 2
    assert count(text, requests, method="POST", route="/v1/sessions", status="413") == 1
    assert count(text, requests, method="GET", route="/viewer", status=status) == 1
    assert count(text, requests, method="GET", route="unmatched", status="404") == 1
    assert count(text, requests, route="unmatched", status="413") == 0
    latency = "roadheader_http_request_duration_seconds_count"
    assert count(text, latency, method="POST", route="/v1/plans") == 2


async def test_worker_replacements_are_a_counter_from_zero(tmp_path: Path) -> None:
    app = create_app(settings_for(tmp_path, warm_steps=()))
    async with running(app) as client:
        await wait_ready(client)
        http = raw(client)
        text = (await http.get("/metrics")).text
        family = next(
            f
            for f in text_string_to_metric_families(text)
            if f.name == "roadheader_worker_replacements"
        )
        assert family.type == "counter"
        name = "roadheader_worker_replacements_total"
        for pool in ("solver", "tracking"):
            for reason in REPLACEMENT_REASONS:
                assert [
                    s.value
                    for s in family.samples
                    if s.name == name and s.labels == {"pool": pool, "reason": reason}
                ] == [0.0], (pool, reason)

        solver: WorkerPool = app.state.pool
        os.kill(solver.pids()[0], signal.SIGKILL)
        deadline = time.monotonic() + 60.0
        while count((await http.get("/metrics")).text, name, pool="solver", reason="died") < 1:
            assert time.monotonic() < deadline, "the dead worker was not replaced"
            await asyncio.sleep(0.1)
        text = (await http.get("/metrics")).text
        assert count(text, name, pool="solver", reason="died") == 1
        assert count(text, name, pool="tracking", reason="died") == 0
