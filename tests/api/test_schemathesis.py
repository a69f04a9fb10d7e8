"""Schemathesis against the app's own OpenAPI schema: every operation, all checks, zero failures.

The app runs in-process (schemathesis' ASGI transport runs its lifespan, so the solver worker
process and the SQLite store are real) with one solver worker and budgets generous enough that
no schema-valid request meets a 503 on this 2-core machine. Every operation gets up to 100
generated examples (positive and negative data), derandomized so that a run is reproducible,
and every check schemathesis has is applied to every answer.

The schema is the one ``create_app`` serves at ``/openapi.json``; it is read at import from an
app on an in-memory store that never starts (no worker, no file), and the requests go through
``_AppProxy`` to the app the module fixture builds on a temporary file and runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.python import asgi
from starlette.types import Receive, Scope, Send

from api.main import create_app
from api.settings import Settings
from tests.api.conftest import settings_for

pytestmark = pytest.mark.slow


def _openapi_document() -> dict[str, Any]:
    app = create_app(Settings(database_path=":memory:", solver_workers=1, log_level="WARNING"))
    try:
        return app.openapi()
    finally:
        app.state.store.close()


class _AppProxy:
    """The ASGI app schemathesis calls: every event goes to ``target`` (set by the fixture)."""

    def __init__(self) -> None:
        self.target: Any = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.target is None:
            raise RuntimeError("no app: the test did not request the running_app fixture")
        await self.target(scope, receive, send)


PROXY = _AppProxy()
schema = schemathesis.openapi.from_dict(_openapi_document())
schema.app = PROXY


@pytest.fixture(scope="module")
def running_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The app on a temporary SQLite file, its lifespan run by schemathesis, until ready."""
    PROXY.target = create_app(
        settings_for(
            tmp_path_factory.mktemp("schemathesis"),
            solver_workers=1,
            solve_timeout_s=120.0,
            simulate_timeout_s=600.0,
            queue_wait_s=600.0,
        )
    )
    try:
        with asgi.get_client(PROXY) as client:  # starts the lifespan: the worker, the store
            deadline = time.monotonic() + 120.0
            while client.get("/readyz").status_code != 200:
                if time.monotonic() > deadline:
                    raise TimeoutError("the app did not become ready")
                time.sleep(0.05)
        yield
    finally:
        asgi.shutdown_lifespans()  # the worker process stops, the store closes
        PROXY.target = None


def test_every_check_is_enabled() -> None:
    """``call_and_validate()`` runs the checks the config enables: that is every one there is."""
    load_all_checks()
    names = CHECKS.get_all_names()
    assert {"not_a_server_error", "negative_data_rejection", "positive_data_acceptance"} <= set(
        names
    )
    config = schema.config.checks_config_for(operation=None, phase=None)
    assert [n for n in names if not config.get_by_name(name=n).enabled] == []


@schema.parametrize()
@settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_every_operation_conforms_to_the_schema(case: Any, running_app: None) -> None:
    case.call_and_validate()
