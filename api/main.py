"""The HTTP service: ``create_app(settings)`` builds it; ``api.main:app`` serves it under uvicorn.

``uvicorn api.main:app`` needs a module-level ASGI app, but the settings must not be read at
import (docs/style: no settings object built at import). ``app`` is therefore a small lazy ASGI
callable: the first ASGI event (uvicorn's lifespan startup) builds ``create_app(load_settings())``
and every later event goes to that app. ``uvicorn --factory api.main:app_from_env`` is the
equivalent with uvicorn's own factory support, and ``serve()`` (``roadheader serve``) starts it
programmatically.

The edge, outermost first: request context (request id, access log, metrics, last-resort 500),
the API key, the body-size limit; then FastAPI's routing and the problem handlers of
``api.problems``.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import re
import sys
import time
import uuid
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from datetime import UTC, datetime
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api import (
    problems,
    routes_health,
    routes_plans,
    routes_sessions,
    routes_simulations,
    routes_viewer,
)
from api.problems import REQUEST_ID, problem, problem_response
from api.routes_health import Metrics
from api.schemas import ProblemOut
from api.sessions import SessionService
from api.settings import Settings, load_settings
from api.store import SQLiteSessionStore
from api.workers import WorkerPool

log = logging.getLogger("api")
access_log = logging.getLogger("api.access")

CLIENT_CLOSED_REQUEST = 499
"""Status logged and counted for a request whose client went away before the answer (nginx's
499); nothing is sent, and it is not a server error."""

OPEN_PATHS = ("/livez", "/readyz", "/metrics", "/docs", "/openapi.json", "/redoc")
_REQUEST_ID_OK = re.compile(r"^[A-Za-z0-9._:/+=-]{1,128}$")


# --- logging -----------------------------------------------------------------------------------

_STANDARD_ATTRS = set(vars(logging.makeLogRecord({}))) | {
    "message",
    "asctime",
    "taskName",
    "color_message",  # uvicorn's coloured copy of the message
}


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message, request id, and any extras."""

    def format(self, record: logging.LogRecord) -> str:
        data: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        request_id = REQUEST_ID.get()
        if request_id is not None:
            data["request_id"] = request_id
        for key, value in vars(record).items():
            if key not in _STANDARD_ATTRS and not key.startswith("_"):
                data[key] = value
        if record.exc_info:
            data["exception"] = self.formatException(record.exc_info)
        return json.dumps(data, default=str)


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time (test runners swap it)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _: Any) -> None:
        pass


def configure_logging(level: str) -> None:
    """JSON lines on stderr for ``api.*`` and uvicorn's own loggers (idempotent).

    uvicorn's handlers are replaced (its ``uvicorn.error`` propagates to ``uvicorn``), and its
    access log is switched off: ``api.access`` logs every request with its id and route.
    """
    handler = _StderrHandler()
    handler.setFormatter(JsonFormatter())
    for name in ("api", "uvicorn"):
        logger = logging.getLogger(name)
        logger.handlers = [handler]
        logger.propagate = False
        logger.setLevel(level)
    error = logging.getLogger("uvicorn.error")
    error.handlers = []
    error.propagate = True
    logging.getLogger("uvicorn.access").disabled = True


# --- middleware --------------------------------------------------------------------------------


def _header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return bytes(value)
    return None


async def _send_problem(
    scope: Scope, receive: Receive, send: Send, body: ProblemOut, headers: dict[str, str] | None
) -> None:
    await problem_response(body, headers)(scope, receive, send)


def _bare_problem(scope: Scope, kind: str, detail: str) -> ProblemOut:
    out = problem(None, kind, detail)
    return out.model_copy(update={"instance": scope.get("path"), "request_id": REQUEST_ID.get()})


class RequestContext:
    """Request id (``X-Request-ID`` honoured or made), access log, metrics, last-resort 500;
    a client that disconnects before its answer is logged and counted as 499."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = (_header(scope, b"x-request-id") or b"").decode("latin-1")
        request_id = given if _REQUEST_ID_OK.match(given) else uuid.uuid4().hex
        token = REQUEST_ID.set(request_id)
        t0 = time.perf_counter()
        status = 500
        started = disconnected = False

        async def receive_wrapper() -> Message:
            nonlocal disconnected
            message = await receive()
            if message["type"] == "http.disconnect":
                disconnected = True
            return message

        async def send_wrapper(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                started = True
                status = message["status"]
                message["headers"] = [
                    *message.get("headers", []),
                    (b"x-request-id", request_id.encode()),
                ]
            await send(message)

        try:
            await self.app(scope, receive_wrapper, send_wrapper)
        except Exception:
            if disconnected and not started:
                pass  # the client went away mid-request: nobody to answer (499 below)
            else:
                log.exception("unhandled error", extra={"path": scope.get("path")})
                if not started:
                    body = _bare_problem(
                        scope, "internal-error", "an unexpected error; it is logged"
                    )
                    await _send_problem(scope, receive, send_wrapper, body, None)
        finally:
            if disconnected and not started:
                status = CLIENT_CLOSED_REQUEST
            seconds = time.perf_counter() - t0
            route = getattr(scope.get("route"), "path", None) or "unmatched"
            self.metrics.observe_request(scope["method"], route, status, seconds)
            access_log.info(
                "%s %s %d",
                scope["method"],
                scope.get("path"),
                status,
                extra={"route": route, "status": status, "duration_ms": round(seconds * 1e3, 2)},
            )
            REQUEST_ID.reset(token)


class ApiKeyGuard:
    """With a key configured, /v1/* needs ``Authorization: Bearer KEY`` or ``X-API-Key: KEY``."""

    def __init__(self, app: ASGIApp, api_key: str | None) -> None:
        self.app = app
        self.key = None if api_key is None else api_key.encode()

    def _authorised(self, scope: Scope) -> bool:
        assert self.key is not None
        candidates = []
        auth = _header(scope, b"authorization")
        if auth is not None and auth[:7].lower() == b"bearer ":
            candidates.append(auth[7:].strip())
        x_key = _header(scope, b"x-api-key")
        if x_key is not None:
            candidates.append(x_key.strip())
        # compare every candidate, in constant time each, so timing says nothing about the key
        return any([hmac.compare_digest(c, self.key) for c in candidates])

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "") if scope["type"] == "http" else ""
        guarded = path == "/v1" or path.startswith("/v1/")
        if self.key is None or not guarded or self._authorised(scope):
            await self.app(scope, receive, send)
            return
        body = _bare_problem(
            scope, "unauthorized", "send the API key as 'Authorization: Bearer KEY' or 'X-API-Key'"
        )
        await _send_problem(scope, receive, send, body, {"WWW-Authenticate": "Bearer"})


class BodyLimit:
    """413 for a body over ``limit`` bytes: by Content-Length up front, else while reading.

    The body (at most ``limit`` bytes) is read here and replayed to the app, so the app never
    sees a partial body and the 413 is always a clean answer.
    """

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def _too_large(self, scope: Scope, receive: Receive, send: Send) -> None:
        body = _bare_problem(
            scope, "payload-too-large", f"the request body is over {self.limit} bytes"
        )
        await _send_problem(scope, receive, send, body, {"Connection": "close"})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = _header(scope, b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await self._too_large(scope, receive, send)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.limit:
                await self._too_large(scope, receive, send)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if replayed:
                return await receive()
            replayed = True
            return {"type": "http.request", "body": b"".join(chunks), "more_body": False}

        await self.app(scope, replay, send)


# --- the app -----------------------------------------------------------------------------------


def create_app(settings: Settings) -> FastAPI:
    """The service for ``settings``: routes, problem handlers, middleware, workers and store.

    The store is opened here; the worker processes start with the app's lifespan (uvicorn runs
    it; tests enter ``app.router.lifespan_context(app)``) and are stopped at its end.
    """
    configure_logging(settings.log_level)
    metrics = Metrics()
    store = SQLiteSessionStore(settings.database_path)
    pool = WorkerPool(
        settings.solver_workers,
        name="solver",
        warm_steps=settings.warm_steps,
        queue_limit=settings.queue_limit,
        queue_wait_s=settings.queue_wait_s,
        start_timeout_s=settings.worker_start_timeout_s,
        nice=settings.solver_nice,
        bulk_limit=max(1, settings.solver_workers - 1),
        observer=metrics.observe_job,
        on_replace=metrics.observe_replacement,
    )
    tracking = WorkerPool(
        settings.tracking_workers,
        name="tracking",
        warm_steps=settings.warm_steps,
        queue_limit=settings.tracking_queue_limit,
        queue_wait_s=settings.queue_wait_s,
        start_timeout_s=settings.worker_start_timeout_s,
        observer=metrics.observe_job,
        on_replace=metrics.observe_replacement,
    )
    metrics.track_pools(pool, tracking)
    sessions = SessionService(store, pool, settings.solve_timeout_s, tracking)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        tracking.start()
        pool.start()
        log.info(
            "service starting",
            extra={
                "workers": settings.solver_workers,
                "tracking_workers": settings.tracking_workers,
                "database": str(settings.database_path),
            },
        )
        try:
            yield
        finally:
            await asyncio.gather(pool.close(), tracking.close())
            store.close()
            log.info("service stopped")

    app = FastAPI(
        title="roadheader path-correction planner",
        version="1.0.0",
        description=(
            "Plans and tracks path corrections of a boom roadheader. JSON, SI units, the unit "
            "in every numeric field's name, angles in degrees, the mine frame (x east, y north, "
            "metres; headings from +x, counter-clockwise). Errors are RFC 9457 problem details."
        ),
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.pool = pool
    app.state.tracking = tracking
    app.state.store = store
    problems.install(app, settings.retry_after_s)
    app.include_router(routes_plans.build(pool, settings))
    app.include_router(routes_sessions.build(sessions))
    app.include_router(routes_simulations.build(pool, settings))
    app.include_router(routes_health.build(store, pool, tracking, metrics))
    app.include_router(routes_viewer.build())
    # added last = outermost: the context sees every answer, the 413 guard runs after the key
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    key = settings.api_key.get_secret_value() if settings.api_key is not None else None
    app.add_middleware(ApiKeyGuard, api_key=key)
    app.add_middleware(RequestContext, metrics=metrics)
    _install_openapi(app)
    return app


def _install_openapi(app: FastAPI) -> None:
    """OpenAPI with the problem schema among the components (the problem responses use it)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            if "ProblemOut" not in components:
                js = ProblemOut.model_json_schema(ref_template="#/components/schemas/{model}")
                for name, sub in js.pop("$defs", {}).items():
                    components.setdefault(name, sub)
                components["ProblemOut"] = js
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def app_from_env() -> FastAPI:
    """The app with settings from the environment (``uvicorn --factory api.main:app_from_env``)."""
    return create_app(load_settings())


class LazyApp:
    """An ASGI app that builds ``app_from_env()`` on its first event (see the module docstring)."""

    def __init__(self) -> None:
        self._app: FastAPI | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self._app is None:  # one event loop: no await between the check and the build
            try:
                self._app = app_from_env()
            except Exception as exc:
                if scope["type"] != "lifespan":
                    raise
                # Tell the server the start failed, so that it exits instead of serving 500s
                # (uvicorn's "auto" lifespan would otherwise take a raise for "unsupported").
                await receive()  # lifespan.startup
                await send({"type": "lifespan.startup.failed", "message": repr(exc)})
                return
        await self._app(scope, receive, send)


app = LazyApp()


def serve(host: str = "127.0.0.1", port: int = 8000) -> None:
    """Run the service under uvicorn until interrupted (``roadheader serve``)."""
    import uvicorn

    settings = load_settings()
    configure_logging(settings.log_level)
    uvicorn.run(create_app(settings), host=host, port=port, log_config=None, access_log=False)
