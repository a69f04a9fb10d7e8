"""The OpenAPI document as generated clients need it, and the answers that it describes.

The document ``create_app`` serves at ``/openapi.json`` is valid OpenAPI 3.1
(``openapi-spec-validator``), names every operation (``operationId``), declares the API key as two
security schemes on every /v1 operation (optional without a key configured: the empty
requirement), declares the headers the service sends (``X-Request-ID`` on every answer,
``Location`` on a 201, ``Retry-After`` on a 503 problem, ``WWW-Authenticate`` on a 401), documents
no 413 or 422 on an operation that takes no body, and carries the package's version. The real
answers carry the declared headers (schemathesis checks every declared, required header too),
and ``HEAD /livez`` and ``HEAD /readyz`` answer the status and headers of the GET without a body.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Any

import pytest
from openapi_spec_validator import validate

from api.main import create_app
from api.settings import Settings
from tests.api.conftest import (
    TRACKING_PLAN_REQUEST,
    raw,
    running,
    service,
    settings_for,
    wait_ready,
)

OPERATION_IDS = {
    ("post", "/v1/plans"): "createPlan",
    ("post", "/v1/plans/compare"): "comparePlans",
    ("post", "/v1/sessions"): "createSession",
    ("get", "/v1/sessions/{session_id}"): "getSession",
    ("delete", "/v1/sessions/{session_id}"): "cancelSession",
    ("post", "/v1/sessions/{session_id}/measurements"): "sendMeasurement",
    ("post", "/v1/sessions/{session_id}/relocalise"): "relocaliseSession",
    ("post", "/v1/simulations"): "createSimulation",
    ("get", "/livez"): "livez",
    ("head", "/livez"): "headLivez",
    ("get", "/readyz"): "readyz",
    ("head", "/readyz"): "headReadyz",
    ("get", "/metrics"): "metrics",
}
"""Every operation of the v1 contract and its operationId (the names generated clients use)."""

PROBLEM = "application/problem+json"


def document(**settings: Any) -> dict[str, Any]:
    app = create_app(Settings(database_path=":memory:", log_level="WARNING", **settings))
    try:
        return app.openapi()
    finally:
        app.state.store.close()


@pytest.fixture(scope="module")
def open_doc() -> dict[str, Any]:
    return document()


@pytest.fixture(scope="module")
def keyed_doc() -> dict[str, Any]:
    return document(api_key="k3y")


def operations(doc: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(m, p): op for p, item in doc["paths"].items() for m, op in item.items()}


def test_the_document_is_valid_openapi_3_1(
    open_doc: dict[str, Any], keyed_doc: dict[str, Any]
) -> None:
    for doc in (open_doc, keyed_doc):
        assert doc["openapi"].startswith("3.1")
        validate(doc)  # raises on an invalid document


def test_every_operation_has_its_operation_id(open_doc: dict[str, Any]) -> None:
    ids = {key: op["operationId"] for key, op in operations(open_doc).items()}
    assert ids == OPERATION_IDS


def test_the_version_is_the_package_version(open_doc: dict[str, Any]) -> None:
    assert open_doc["info"]["version"] == metadata.version("roadheader-planner")


def test_the_api_key_is_a_security_scheme_of_every_v1_operation(
    open_doc: dict[str, Any], keyed_doc: dict[str, Any]
) -> None:
    schemes = keyed_doc["components"]["securitySchemes"]
    assert schemes["bearerAuth"] == {**schemes["bearerAuth"], "type": "http", "scheme": "bearer"}
    assert schemes["apiKeyHeader"]["type"] == "apiKey"
    assert (schemes["apiKeyHeader"]["in"], schemes["apiKeyHeader"]["name"]) == (
        "header",
        "X-API-Key",
    )
    for doc, required in ((keyed_doc, True), (open_doc, False)):
        for (method, path), op in operations(doc).items():
            if not path.startswith("/v1/"):
                assert "security" not in op, (method, path)  # health and metrics stay open
                continue
            either = [{"bearerAuth": []}, {"apiKeyHeader": []}]
            assert op["security"] == (either if required else [*either, {}]), (method, path)
            assert "401" in op["responses"], (method, path)


def test_every_answer_declares_its_headers(keyed_doc: dict[str, Any]) -> None:
    headers = keyed_doc["components"]["headers"]
    assert {"X-Request-ID", "Location", "Retry-After", "WWW-Authenticate"} <= set(headers)
    for (method, path), op in operations(keyed_doc).items():
        for status, answer in op["responses"].items():
            declared = set(answer.get("headers", {}))
            where = (method, path, status)
            assert "X-Request-ID" in declared, where
            assert ("Location" in declared) == (status == "201"), where
            assert ("WWW-Authenticate" in declared) == (status == "401"), where
            problem_503 = status == "503" and PROBLEM in answer.get("content", {})
            assert ("Retry-After" in declared) == problem_503, where
    created = operations(keyed_doc)[("post", "/v1/sessions")]["responses"]
    assert "201" in created and "200" not in created
    # /readyz's 503 is its own body, sent without Retry-After
    assert "Retry-After" not in operations(keyed_doc)[("get", "/readyz")]["responses"]["503"].get(
        "headers", {}
    )


def test_no_body_means_no_413_and_no_422(open_doc: dict[str, Any]) -> None:
    for (method, path), op in operations(open_doc).items():
        if "requestBody" in op:
            assert {"413", "422"} <= set(op["responses"]), (method, path)
        else:
            assert not {"413", "422"} & set(op["responses"]), (method, path)
    for key in (("get", "/v1/sessions/{session_id}"), ("delete", "/v1/sessions/{session_id}")):
        assert {"200", "401", "404", "503"} == set(operations(open_doc)[key]["responses"])
    # FastAPI's own validation-error schema is not left behind unused
    assert "HTTPValidationError" not in open_doc["components"]["schemas"]


def test_head_operations_describe_no_body(open_doc: dict[str, Any]) -> None:
    for path in ("/livez", "/readyz"):
        for status, answer in open_doc["paths"][path]["head"]["responses"].items():
            assert "content" not in answer, (path, status)


@pytest.mark.anyio
async def test_the_declared_headers_are_sent(tmp_path: Path) -> None:
    async with service(tmp_path, api_key="k3y", warm_steps=(20,)) as client:
        http = raw(client)
        key = {"X-API-Key": "k3y"}
        created = await http.post(
            "/v1/sessions", json={"plan_request": TRACKING_PLAN_REQUEST}, headers=key
        )
        assert created.status_code == 201
        assert created.headers["location"] == f"/v1/sessions/{created.json()['session_id']}"
        assert created.headers["x-request-id"]
        refused = await http.get("/v1/sessions/x")
        assert refused.status_code == 401
        assert refused.headers["www-authenticate"] == "Bearer"
        assert refused.headers["x-request-id"]
    (tmp_path / "shed").mkdir()
    async with service(tmp_path / "shed", queue_limit=0, warm_steps=()) as client:
        shed = await raw(client).post("/v1/plans", json={"start": TRACKING_PLAN_REQUEST["start"]})
        assert shed.status_code == 503
        assert int(shed.headers["retry-after"]) >= 0
        assert shed.headers["content-type"] == PROBLEM


@pytest.mark.anyio
async def test_head_livez_and_readyz_answer_the_get_without_its_body(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    app = create_app(settings_for(tmp_path, warm_steps=()))
    async with running(app) as client:
        await wait_ready(client)
        http = raw(client)
        for path in ("/livez", "/readyz"):
            get, head = await http.get(path), await http.head(path)
            assert head.status_code == get.status_code == 200, path
            assert head.content == b"", path
            assert head.headers["content-type"] == "application/json", path
            assert int(head.headers["content-length"]) == len(get.content), path
            assert head.headers["x-request-id"]
        monkeypatch.setattr(app.state.store, "ping", lambda: False)  # the store stops answering
        get, head = await http.get("/readyz"), await http.head("/readyz")
        assert head.status_code == get.status_code == 503
        assert head.content == b""
        assert int(head.headers["content-length"]) == len(get.content)
        assert (await http.head("/livez")).status_code == 200
