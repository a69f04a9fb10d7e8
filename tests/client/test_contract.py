"""The service validates and serialises with the client's models: ``api.schemas`` re-exports the
classes of ``roadheader_client.models`` (the same objects, not copies), and every schema of the
served OpenAPI document is one of them (or a comparison's patch of one), so the client and the
service cannot disagree on the contract."""

from __future__ import annotations

from typing import Any, get_args

from pydantic import BaseModel

import api.schemas
import roadheader_client.models
from api.main import create_app
from api.settings import Settings


def _client_models() -> dict[str, type[BaseModel]]:
    exported = (getattr(roadheader_client.models, n) for n in roadheader_client.models.__all__)
    return {m.__name__: m for m in exported if isinstance(m, type) and issubclass(m, BaseModel)}


def _reachable(models: list[type[BaseModel]]) -> set[str]:
    """The names of ``models`` and of every model their fields hold, at any depth."""
    seen: dict[str, type[BaseModel]] = {}
    todo = list(models)
    while todo:
        model = todo.pop()
        if model.__name__ in seen:
            continue
        seen[model.__name__] = model
        for field in model.model_fields.values():
            todo.extend(_models_in(field.annotation))
    return set(seen)


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in get_args(annotation) for m in _models_in(arg)]


def test_the_services_wire_models_are_the_clients() -> None:
    models = _client_models()
    assert len(models) > 50  # every request and answer, not a few
    for name, model in models.items():
        assert getattr(api.schemas, name) is model, name
        assert model.__module__.startswith("roadheader_client.models."), name


def test_every_schema_the_service_serves_is_a_client_model() -> None:
    app = create_app(Settings(database_path=":memory:", log_level="WARNING"))
    try:
        served = set(app.openapi()["components"]["schemas"])
    finally:
        app.state.store.close()
    assert {"PlanRequestModel", "PlanOut", "SessionOut", "ProblemOut"} <= served
    assert served <= _reachable(list(_client_models().values()))
