"""Schemathesis against the app's own OpenAPI schema: every operation, all checks, zero failures.

The app runs in-process (schemathesis' ASGI transport; the solver worker process and the SQLite
store are real) with one solver worker and budgets generous enough that no schema-valid request
meets a 503 on this 2-core machine. Per operation schemathesis runs its coverage phase (the
schema's boundary values, each field missing or of the wrong type, undeclared methods: several
hundred requests for a body-taking operation) and then 100 generated examples of positive and
negative data (``max_examples=100``; an operation without parameters has only one), derandomized
so that every run sends the same requests. About two minutes in all here, most of it in
``POST /v1/plans`` and ``/v1/plans/compare`` (one solve per schema-valid request that is not
refused up front); ``POST /v1/simulations`` is kept at its honest bound (``max_steps`` up to
200) and takes about 15 s.

Every check schemathesis has is applied (``test_every_check_is_enabled``), with one refinement:
``positive_data_acceptance`` says that a schema-valid request must not get 4xx, and this API
answers some schema-valid requests with a documented 422 -- the planner's verdict on a
well-formed request (``PLANNER_VERDICTS``: no plan meets the requirements, ...) and the rules
between fields that a JSON schema cannot state (``CROSS_FIELD_RULES``: ``min_step_m`` at most
``max_step_m``, a corridor wider than the machine, ...; listed in the 422's description of every
/v1 operation). ``positive_data_accepted`` runs schemathesis' check and lets exactly those
through; a schema-valid request refused for anything else (request validation stricter than the
schema, a single-field bound of the planner that the schema does not state) still fails.

The schema is the one ``create_app`` serves at ``/openapi.json``, read at import from an app on
an in-memory store that never starts (no worker, no file): ``schema.parametrize()`` needs it at
collection (``schemathesis.pytest.from_fixture`` does not run on pytest 9.2). The requests go
through ``_AppProxy`` to the app that the module fixture builds on a temporary file.
"""

from __future__ import annotations

import asyncio
import re
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from fastapi import FastAPI
from hypothesis import HealthCheck, settings
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.openapi.checks import RejectedPositiveData
from schemathesis.python import asgi
from schemathesis.specs.openapi.checks import positive_data_acceptance
from starlette.types import Receive, Scope, Send

from api.main import create_app
from api.problems import PROBLEM_BASE
from api.settings import Settings
from tests.api.conftest import TRACKING_PLAN_REQUEST, settings_for

pytestmark = pytest.mark.slow


def _openapi_document() -> dict[str, Any]:
    app = create_app(Settings(database_path=":memory:", solver_workers=1, log_level="WARNING"))
    try:
        return app.openapi()
    finally:
        app.state.store.close()


class _AppProxy:
    """The ASGI app schemathesis calls: requests go to ``target``, lifespans are the proxy's.

    schemathesis runs an ASGI app's lifespan per test item (it ends them in every item's
    teardown), but the service's store opens with ``create_app`` and closes at the end of its
    lifespan, so the service cannot be restarted. The proxy answers schemathesis' lifespans
    itself and runs the target's lifespan once, on the same event loop (the one the requests
    are served on, which the worker pool's asyncio objects are bound to), from the first
    startup until ``stop()``.
    """

    def __init__(self) -> None:
        self.target: FastAPI | None = None
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopped = threading.Event()
        self._error: BaseException | None = None
        self._task: asyncio.Task[None] | None = None

    async def _serve(self, app: FastAPI, started: asyncio.Future[None]) -> None:
        try:
            async with app.router.lifespan_context(app):
                started.set_result(None)
                assert self._stop is not None
                await self._stop.wait()
        except BaseException as exc:
            self._error = exc
            if not started.done():
                started.set_exception(exc)
        finally:
            self._stopped.set()

    async def _lifespan(self, receive: Receive, send: Send) -> None:
        while True:
            message = await receive()
            if message["type"] == "lifespan.startup":
                if self._stop is None:
                    assert self.target is not None
                    self._loop = asyncio.get_running_loop()
                    self._stop = asyncio.Event()
                    started = self._loop.create_future()
                    self._task = self._loop.create_task(self._serve(self.target, started))
                    await started
                await send({"type": "lifespan.startup.complete"})
            elif message["type"] == "lifespan.shutdown":
                await send({"type": "lifespan.shutdown.complete"})
                return

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.target is None:
            raise RuntimeError("no app: the test did not request the running_app fixture")
        if scope["type"] == "lifespan":
            await self._lifespan(receive, send)
            return
        await self.target(scope, receive, send)

    def stop(self, timeout_s: float = 60.0) -> None:
        """End the target's lifespan (the worker process stops, the store closes)."""
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
            if not self._stopped.wait(timeout_s):
                raise TimeoutError("the app's lifespan did not end")
        self.target, self._loop, self._stop = None, None, None
        if self._error is not None:
            raise self._error


PROXY = _AppProxy()
schema = schemathesis.openapi.from_dict(_openapi_document())
schema.app = PROXY


@pytest.fixture(scope="module")
def running_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The app on a temporary SQLite file, its lifespan run once for the module, until ready."""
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
        with asgi.get_client(PROXY) as client:  # the first lifespan startup starts the app
            deadline = time.monotonic() + 120.0
            while client.get("/readyz").status_code != 200:
                if time.monotonic() > deadline:
                    raise TimeoutError("the app did not become ready")
                time.sleep(0.05)
        yield
    finally:
        asgi.shutdown_lifespans()
        PROXY.stop()


def test_every_check_is_enabled() -> None:
    """``call_and_validate()`` runs the checks the config enables: that is every one there is."""
    load_all_checks()
    names = CHECKS.get_all_names()
    assert {"not_a_server_error", "negative_data_rejection", "positive_data_acceptance"} <= set(
        names
    )
    config = schema.config.checks_config_for(operation=None, phase=None)
    assert [n for n in names if not config.get_by_name(name=n).enabled] == []


PLANNER_VERDICTS = {
    PROBLEM_BASE + kind for kind in ("plan-infeasible", "solver-failed", "filter-diverged")
}
"""Problem types that answer a well-formed request: no plan meets its requirements, the solver
found none, the estimator diverged. They are the planner's verdict on the request, not a
rejection of its form."""

CROSS_FIELD_RULES = {
    "limits.min_step_m": "at most limits.max_step_m",
    "requirements.final_along_max_m": "at least requirements.final_along_min_m",
    "roadway.width_m": "wider than vehicle.width_m; half of it below the smallest arc radius",
    "start": "within 10 scene sizes of the centre line (scene: vehicle length, roadway width); "
    "on a roadway with bends within the corridor plus half its width and at most a machine "
    "length behind the centre line's start",
    "roadway.point": "not with roadway.centre_line",
    "roadway.heading_deg": "not with roadway.centre_line",
    "roadway.centre_line": "a corridor that does not overlap itself",
    "roadway.centre_line.elements": "reach past the plan (the start's chainage plus (max_steps + "
    "follow_on_steps) x max_step_m); at most 4 elements within the plan's reach",
    "roadway.centre_line.elements.N.radius_m": "at least limits.max_step_m / "
    "limits.max_turn_deg_per_step (in rad)",
    "roadway.centre_line.elements.N.length_m": "an arc turns less than a full circle",
    "keep_out.N.polygon": "a simple polygon with 3 to 256 distinct vertices and a positive area",
    "keep_out.N.name": "zone names are unique",
    "vehicle.reference_from_front_m": "at most vehicle.length_m",
    "vehicle.track_gauge_m": "at most vehicle.width_m",
    "filter.slip_high": "at least filter.slip_low",
    "noise.slip_high": "at least noise.slip_low",
    "controller.k1_per_step": "k1_per_step + eps1_m_per_step / delta1_m below 1",
    "controller.k2_per_step": "k2_per_step + eps2_deg_per_step / delta2_deg (in rad) below 1",
    "name": "variant names are unique",
    "start_offset.lateral_m": "keeps the simulated start inside the corridor",
    "start_offset.along_m": "keeps the simulated start inside the corridor",
}
"""The constraints between fields that a JSON schema cannot state, by the field a 422
invalid-input names (after its ``plan_request.``, ``base.`` or ``variants.N.`` prefix). The
service checks them and answers 422 (declared on every /v1 operation); a schema-valid request
rejected for any other field is a failure: its constraint belongs in the schema. A list index
in the path is ``N`` here (``keep_out.N.polygon``)."""

_PREFIX = re.compile(r"^(plan_request\.|base\.|variants\.\d+\.)+")
_INDEX = re.compile(r"\.\d+(?=\.|$)")


def _rule_of(field: str) -> str:
    """The ``CROSS_FIELD_RULES`` key of an error's field: no request prefix, indices as N.

    >>> _rule_of("variants.2.roadway.centre_line.elements.1.radius_m")
    'roadway.centre_line.elements.N.radius_m'
    """
    return _INDEX.sub(".N", _PREFIX.sub("", field))


def _planner_rejection(response: Any) -> bool:
    """A 422 that is the planner's verdict or one of ``CROSS_FIELD_RULES``."""
    if response.status_code != 422:
        return False
    body = response.json()
    if body.get("type") in PLANNER_VERDICTS:
        return True
    if body.get("type") != PROBLEM_BASE + "invalid-input" or not body.get("errors"):
        return False
    return all(_rule_of(e["field"]) in CROSS_FIELD_RULES for e in body["errors"])


def positive_data_accepted(ctx: Any, response: Any, case: Any) -> bool | None:
    """schemathesis' ``positive_data_acceptance``, less the planner's documented 422s."""
    try:
        return positive_data_acceptance(ctx, response, case)
    except RejectedPositiveData:
        if _planner_rejection(response):
            return None
        raise


REQUEST_TIMEOUT_S = 300.0
"""Client-side read timeout of one generated request [s]: a request for a step limit the worker has
not built first waits for that build (seconds, tens of them on a loaded machine)."""
SLOW_AND_FILTERED = [HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large]
"""Solves take 50-500 ms, and schemathesis filters its own draws (negative data, unique items)."""


@schema.parametrize()
@settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=SLOW_AND_FILTERED,
)
def test_every_operation_conforms_to_the_schema(case: Any, running_app: None) -> None:
    case.call_and_validate(
        excluded_checks=[positive_data_acceptance],
        additional_checks=[positive_data_accepted],
        timeout=REQUEST_TIMEOUT_S,
    )


MEASUREMENTS = "/v1/sessions/{session_id}/measurements"


class LiveSessions:
    """Sessions to send generated measurements to: a new one whenever the last has closed."""

    def __init__(self) -> None:
        self.session_id: str | None = None
        self.opened = 0

    def next(self, client: Any) -> tuple[str, int]:
        """An open session and its next sequence."""
        if self.session_id is not None:
            data = client.get(f"/v1/sessions/{self.session_id}").json()
            if data["status"] == "executing":
                return self.session_id, data["next_sequence"]
        created = client.post("/v1/sessions", json={"plan_request": TRACKING_PLAN_REQUEST})
        assert created.status_code == 201, created.text
        self.session_id = created.json()["session_id"]
        self.opened += 1
        return self.session_id, 1


@pytest.fixture(scope="module")
def live_sessions(running_app: None) -> LiveSessions:
    return LiveSessions()


@schema.include(path=MEASUREMENTS, method="POST").parametrize()
@settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=SLOW_AND_FILTERED,
)
def test_measurements_of_a_live_session_conform(case: Any, live_sessions: LiveSessions) -> None:
    """Generated measurements sent to a real, open session (above, the generated session ids
    all meet 404): a positive body gets the session's next sequence, so the tracker takes
    arbitrary schema-valid poses; the rest meet 409 or 422."""
    with asgi.get_client(PROXY) as client:
        session_id, sequence = live_sessions.next(client)
    case.path_parameters = {"session_id": session_id}
    if (
        case.meta is not None
        and case.meta.generation.mode.is_positive
        and isinstance(case.body, dict)
    ):
        case.body["sequence"] = sequence
    case.call_and_validate(
        excluded_checks=[positive_data_acceptance],
        additional_checks=[positive_data_accepted],
        timeout=REQUEST_TIMEOUT_S,
    )
