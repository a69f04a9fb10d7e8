"""Problems that say how to fix the input (api/problem_hints.py), and the split of
``solver-failed`` into a final and a retryable type (api/problems.py).

A body without a JSON content type is told to send JSON; an unknown field gets the closest field
of the model at its place; a ``SolverFailed`` whose IPOPT status is the machine's (out of
memory, an exception in the linear solver) is 503 ``solver-failed-retryable`` with Retry-After,
every other one the final 422 ``solver-failed``. The radians hint needs plans: it is in
tests/api/test_bearings.py, beside the service that plans.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from api.jobs import FailedJob
from api.problems import PROBLEM_BASE, PROBLEMS, install, planner_problem
from planner.model.errors import MACHINE_STATUSES, SolverFailed
from tests.api.conftest import PLAN_BODY, WORKED_START, raw, service

pytestmark = pytest.mark.anyio

JSON_HINT = "send JSON with Content-Type: application/json"
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
async def http(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[httpx.AsyncClient]:
    """A service whose workers build no solver: every request here fails validation first."""
    async with service(tmp_path_factory.mktemp("hints"), warm_steps=()) as client:
        yield raw(client)


def _errors(response: httpx.Response) -> dict[str, str]:
    assert response.status_code == 422, response.text
    problem = response.json()
    assert problem["type"] == PROBLEM_BASE + "invalid-input"
    return {e["field"]: e["message"] for e in problem["errors"]}


# --- content type ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("headers", "got"),
    [({"content-type": "text/plain"}, "text/plain"), ({}, "no Content-Type")],
)
async def test_a_body_that_is_not_json_is_told_to_send_json(
    http: httpx.AsyncClient, headers: dict[str, str], got: str
) -> None:
    valid_json = b'{"start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}}'
    response = await http.post("/v1/plans", content=valid_json, headers=headers)
    assert _errors(response) == {"body": f"{JSON_HINT} (got {got})"}
    assert JSON_HINT in response.json()["detail"]
    assert response.json()["errors"][0]["type"] == "content_type"


async def test_the_json_hint_applies_to_every_body(http: httpx.AsyncClient) -> None:
    measurement = b'{"sequence": 1, "pose": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}}'
    response = await http.post(
        "/v1/sessions/ses-unknown/measurements",
        content=measurement,
        headers={"content-type": "text/plain; charset=utf-8"},
    )
    assert _errors(response) == {"body": f"{JSON_HINT} (got text/plain; charset=utf-8)"}


async def test_json_content_types_get_the_json_errors(http: httpx.AsyncClient) -> None:
    for content_type in ("application/json", "application/json; charset=utf-8"):
        response = await http.post(
            "/v1/plans", content=b"{", headers={"content-type": content_type}
        )
        (message,) = _errors(response).values()
        assert message.startswith("malformed JSON"), content_type


# --- did you mean ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "field", "meant"),
    [
        ({**PLAN_BODY, "limits": {"max_stpes": 20}}, "limits.max_stpes", "max_steps"),
        ({**PLAN_BODY, "quailty": "best"}, "quailty", "quality"),
        ({"start": {**WORKED_START, "bearing": 355.0}}, "start.bearing", "bearing_deg"),
        (
            {
                **PLAN_BODY,
                "roadway": {
                    "centre_line": {
                        "start": {"x_m": 2.0, "y_m": -10.0},
                        "heading_deg": 90.0,
                        "elements": [{"kind": "line", "lenght_m": 50.0}],
                    }
                },
            },
            "roadway.centre_line.elements.0.lenght_m",
            "length_m",
        ),
    ],
)
async def test_an_unknown_field_gets_a_did_you_mean(
    http: httpx.AsyncClient, body: dict[str, Any], field: str, meant: str
) -> None:
    errors = _errors(await http.post("/v1/plans", json=body))
    assert errors[field] == f"Extra inputs are not permitted; did you mean {meant!r}?"


async def test_did_you_mean_reads_the_model_of_each_route(http: httpx.AsyncClient) -> None:
    pose = {"x_m": 0.8, "y_m": 0.0, "headng_deg": 95.0}
    errors = _errors(
        await http.post("/v1/sessions/ses-x/measurements", json={"sequence": 1, "pose": pose})
    )
    assert errors["pose.headng_deg"].endswith("did you mean 'heading_deg'?")
    compare = {"base": PLAN_BODY, "variants": [{"name": "a", "limits": {"max_stepm": 0.5}}]}
    errors = _errors(await http.post("/v1/plans/compare", json=compare))
    assert errors["variants.0.limits.max_stepm"].endswith("did you mean 'max_step_m'?")


async def test_a_field_like_none_gets_no_guess(http: httpx.AsyncClient) -> None:
    errors = _errors(await http.post("/v1/plans", json={**PLAN_BODY, "zzzz": 1}))
    assert errors["zzzz"] == "Extra inputs are not permitted"


# --- solver-failed: final or retryable ---------------------------------------------------------


def test_the_solver_failures_are_two_types() -> None:
    final = planner_problem(None, SolverFailed("no plan", "Maximum_Iterations_Exceeded"))
    assert (final.status, final.type) == (422, PROBLEM_BASE + "solver-failed")
    for status in sorted(MACHINE_STATUSES):
        retry = planner_problem(None, SolverFailed("out of memory", status))
        assert (retry.status, retry.type) == (503, PROBLEM_BASE + "solver-failed-retryable")
    # iteration-bounded numerics fail the same way every time: never retryable
    for status in ("Maximum_Iterations_Exceeded", "Restoration_Failed", "Invalid_Number_Detected"):
        assert not SolverFailed("", status).retryable
    # the worker returns the error as a record; the rebuilt error keeps its status
    rebuilt = FailedJob.of(SolverFailed("m", "Insufficient_Memory")).rebuild()
    assert isinstance(rebuilt, SolverFailed) and rebuilt.retryable


async def test_a_retryable_solver_failure_is_answered_with_retry_after() -> None:
    app = FastAPI()
    install(app, retry_after_s=3)

    @app.get("/fail/{status}")
    async def fail(status: str) -> None:
        raise SolverFailed(f"IPOPT: {status}", status)

    transport = httpx.ASGITransport(app=app)
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
        retry = await client.get("/fail/Insufficient_Memory")
        final = await client.get("/fail/Maximum_Iterations_Exceeded")
    assert retry.status_code == 503
    assert retry.headers["retry-after"] == "3"
    assert retry.headers["content-type"] == "application/problem+json"
    assert retry.json()["type"] == PROBLEM_BASE + "solver-failed-retryable"
    assert final.status_code == 422
    assert "retry-after" not in final.headers
    assert final.json()["type"] == PROBLEM_BASE + "solver-failed"


def test_every_problem_type_is_documented() -> None:
    text = (ROOT / "docs" / "api.md").read_text()
    for kind in PROBLEMS:
        assert f"| `{kind}` |" in text, kind
