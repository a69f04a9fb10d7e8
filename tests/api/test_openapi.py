"""The OpenAPI document as generated clients need it, and the answers that it describes.

The document ``create_app`` serves at ``/openapi.json`` is valid OpenAPI 3.1
(``openapi-spec-validator``), names every operation (``operationId``), declares the API key as two
security schemes on every /v1 operation (optional without a key configured: the empty
requirement), declares the headers the service sends (``X-Request-ID`` on every answer,
``Location`` on a 201, ``Retry-After`` on a 503 problem, ``WWW-Authenticate`` on a 401), documents
no 413 or 422 on an operation that takes no body, and carries the package's version. Every
property has a description, and every default is a round number in the wire unit (``3.0`` deg,
not ``3.0000000000000004``) that still converts to the planner's default. The real
answers carry the declared headers (schemathesis checks every declared, required header too),
and ``HEAD /livez`` and ``HEAD /readyz`` answer the status and headers of the GET without a body.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import pytest
from openapi_spec_validator import validate

from api.main import create_app
from api.schemas import (
    ControllerModel,
    FilterModel,
    GateModel,
    LimitsModel,
    NoiseModelIn,
    ReplanModel,
    RequirementsModel,
)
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


def _properties(doc: dict[str, Any]) -> Iterator[tuple[str, dict[str, Any]]]:
    """Every property of every component schema, as ``("Model.field", schema)``."""
    for name, schema in doc["components"]["schemas"].items():
        for field, prop in schema.get("properties", {}).items():
            yield f"{name}.{field}", prop


def _defaults(node: Any, where: str = "") -> Iterator[tuple[str, Any]]:
    """Every value under a ``default`` key of a schema, recursively (nested defaults too)."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "default":
                yield from _values(value, where)
            elif key != "examples":
                yield from _defaults(value, f"{where}.{key}")
    elif isinstance(node, list):
        for value in node:
            yield from _defaults(value, where)


def _values(value: Any, where: str) -> Iterator[tuple[str, Any]]:
    if isinstance(value, dict):
        for key, inner in value.items():
            yield from _values(inner, f"{where}.{key}")
    elif isinstance(value, list):
        for inner in value:
            yield from _values(inner, where)
    else:
        yield where, value


def test_every_property_has_a_description(open_doc: dict[str, Any]) -> None:
    properties = dict(_properties(open_doc))
    assert len(properties) > 300  # every model is in the walk (326 when this was written)
    missing = sorted(name for name, prop in properties.items() if not prop.get("description"))
    assert missing == [], f"{len(missing)} of {len(properties)} properties lack a description"


def test_float_defaults_are_round_numbers_in_the_wire_unit(open_doc: dict[str, Any]) -> None:
    defaults = list(_defaults(open_doc["components"]["schemas"]))
    floats = [(where, x) for where, x in defaults if isinstance(x, float)]
    assert len(floats) > 50  # nested request defaults are walked too
    noisy = [(where, x) for where, x in floats if len(repr(x)) > 8 and x != round(x, 6)]
    assert noisy == []
    limits = open_doc["components"]["schemas"]["LimitsModel"]["properties"]
    assert limits["max_turn_deg_per_step"]["default"] == 3.0
    assert limits["max_turn_change_deg_per_step"]["default"] == 1.5


def test_the_round_wire_defaults_are_the_planners_defaults() -> None:
    """The degree defaults are written as literals (3.0, not degrees(radians(3))): each must
    still convert to the planner's own default, to the 6 decimals it is written with."""
    from planner.control.config import FilterConfig, ReplanPolicy
    from planner.control.law import ControllerGains
    from planner.estimation.gating import GateConfig
    from planner.model.problem import Limits, Requirements
    from planner.sim.plant import NoiseModel

    wire = {
        "limits.max_turn_deg_per_step": (LimitsModel(), Limits().max_turn_rad_per_step),
        "limits.max_turn_change_deg_per_step": (
            LimitsModel(),
            Limits().max_turn_change_rad_per_step,
        ),
        "requirements.terminal_heading_tol_deg": (
            RequirementsModel(),
            Requirements().terminal_heading_tol_rad,
        ),
        "controller.eps2_deg_per_step": (ControllerModel(), ControllerGains().eps2),
        "controller.delta2_deg": (ControllerModel(), ControllerGains().delta2),
        "filter.heading_sigma_deg": (FilterModel(), FilterConfig().heading_sigma_rad),
        "noise.heading_sigma_deg": (NoiseModelIn(), NoiseModel().heading_sigma_rad),
        "replan.heading_threshold_deg": (ReplanModel(), ReplanPolicy().heading_threshold_rad),
        "gate.start_heading_tolerance_deg": (GateModel(), GateConfig().start_heading_tolerance_rad),
    }
    for path, (model, rad) in wire.items():
        deg = getattr(model, path.split(".")[1])
        assert deg == round(math.degrees(rad), 6), path
    # and what reaches the planner is its default, exactly where the degrees are round
    assert LimitsModel().max_turn_deg_per_step == 3.0
    assert math.radians(3.0) == Limits().max_turn_rad_per_step
