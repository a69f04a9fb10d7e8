"""The HTTP service: ``create_app(settings)`` builds it; ``api.main:app`` serves it under uvicorn.

``uvicorn api.main:app`` needs a module-level ASGI app, but the settings must not be read at
import (docs/style: no settings object built at import). ``app`` is therefore a small lazy ASGI
callable: the first ASGI event (uvicorn's lifespan startup) builds ``create_app(load_settings())``
and every later event goes to that app. ``uvicorn --factory api.main:app_from_env`` is the
equivalent with uvicorn's own factory support, and ``serve()`` (``roadheader serve``) starts it
programmatically.

The edge, outermost first: the middleware of ``api.middleware`` (request context, the API key,
the body-size limit); then FastAPI's routing, one router per resource (``api.routes_*``), and the
problem handlers of ``api.problems``. Logs are ``api.logs``'. ``/docs`` and ``/redoc`` load
nothing from another origin (``api.routes_docs``).

The OpenAPI document is FastAPI's, completed here for generated clients (``_complete``): the
problem schema among the components, the API key as two security schemes (a bearer token or
``X-API-Key``) on every /v1 operation, required only when the service has a key, the response
headers (``X-Request-ID`` on every answer, ``Location`` on a 201, ``Retry-After`` on a 503 problem,
``WWW-Authenticate`` on a 401), no 413 or 422 on an operation that takes no body, and
``info.version`` the package's version.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.types import Receive, Scope, Send

from api import (
    package_version,
    problems,
    routes_docs,
    routes_health,
    routes_plans,
    routes_sessions,
    routes_simulations,
    routes_viewer,
)
from api.logs import configure_logging
from api.middleware import ApiKeyGuard, BodyLimit, RequestContext
from api.problems import MEDIA_TYPE as PROBLEM_MEDIA_TYPE
from api.routes_health import Metrics
from api.schemas import ProblemOut
from api.sessions import SessionService
from api.settings import Settings, load_settings
from api.store_factory import open_store, store_description
from api.sweeps import ServiceCluster
from api.workers import WorkerPool

log = logging.getLogger("api")


def create_app(settings: Settings) -> FastAPI:
    """The service for ``settings``: routes, problem handlers, middleware, workers and store.

    The store is opened here; the worker processes start with the app's lifespan (uvicorn runs
    it; tests enter ``app.router.lifespan_context(app)``) and are stopped at its end.
    """
    configure_logging(settings.log_level)
    metrics = Metrics()
    store = open_store(settings)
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
    cluster = None
    if settings.dask_scheduler is not None:  # connecting waits as long as a job may queue
        cluster = ServiceCluster(settings.dask_scheduler, settings.queue_wait_s)

    @asynccontextmanager
    async def lifespan(served: FastAPI) -> AsyncIterator[None]:
        tracking.start()
        pool.start()
        log.info(
            "service starting",
            extra={
                "workers": settings.solver_workers,
                "tracking_workers": settings.tracking_workers,
                "database": store_description(settings),
            },
        )
        try:
            if settings.opcua_with_http:  # the OPC UA face on this event loop (api/opcua)
                from api.opcua.run import start_opcua

                served.state.opcua = await start_opcua(sessions, settings)
            yield
        finally:
            if served.state.opcua is not None:
                await served.state.opcua.stop()
            await asyncio.gather(pool.close(), tracking.close())
            if cluster is not None:
                await cluster.close()
            store.close()
            log.info("service stopped")

    app = FastAPI(
        title="roadheader path-correction planner",
        version=package_version(),
        description=(
            "Plans and tracks path corrections of a boom roadheader. JSON, SI units, the unit "
            "in every numeric field's name, angles in degrees, the mine frame (x east, y north, "
            "metres; headings from +x, counter-clockwise). Errors are RFC 9457 problem details."
        ),
        lifespan=lifespan,
        docs_url=None,  # api.routes_docs serves /docs and /redoc without a CDN
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.pool = pool
    app.state.tracking = tracking
    app.state.store = store
    app.state.sessions = sessions
    app.state.opcua = None  # the OPC UA face beside HTTP (opcua_with_http), once started
    problems.install(app, settings.retry_after_s)
    app.include_router(routes_plans.build(pool, settings, cluster))
    app.include_router(routes_sessions.build(sessions))
    app.include_router(routes_simulations.build(pool, settings))
    app.include_router(routes_health.build(store, pool, tracking, metrics))
    app.include_router(routes_viewer.build())
    assert app.openapi_url is not None
    app.include_router(routes_docs.build(app.title, app.openapi_url, app.swagger_ui_parameters))
    # added last = outermost: the context sees every answer, the 413 guard runs after the key
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    key = settings.api_key.get_secret_value() if settings.api_key is not None else None
    app.add_middleware(ApiKeyGuard, api_key=key)
    app.add_middleware(RequestContext, metrics=metrics)
    _install_openapi(app, key_required=key is not None)
    return app


SECURITY_SCHEMES: dict[str, dict[str, Any]] = {
    "bearerAuth": {
        "type": "http",
        "scheme": "bearer",
        "description": "The API key as `Authorization: Bearer KEY` (ROADHEADER_API_KEY).",
    },
    "apiKeyHeader": {
        "type": "apiKey",
        "in": "header",
        "name": "X-API-Key",
        "description": "The API key as `X-API-Key: KEY` (ROADHEADER_API_KEY).",
    },
}
"""The two ways ``api.middleware.ApiKeyGuard`` takes the key; either one is enough."""

RESPONSE_HEADERS: dict[str, dict[str, Any]] = {
    "X-Request-ID": {
        "description": "The request's id: the one sent in X-Request-ID if it is 1-128 of "
        "`A-Za-z0-9._:/+=-`, else one the service made. It is in the logs and in problems.",
        "required": True,
        "schema": {"type": "string"},
    },
    "Location": {
        "description": "The created resource's path.",
        "required": True,
        "schema": {"type": "string", "format": "uri-reference"},
    },
    "Retry-After": {
        "description": "Seconds to wait before retrying (ROADHEADER_RETRY_AFTER_S).",
        "required": True,
        "schema": {"type": "integer", "minimum": 0},
    },
    "WWW-Authenticate": {
        "description": "The scheme to send the key with: `Bearer`.",
        "required": True,
        "schema": {"type": "string"},
    },
}
"""The response headers of ``components.headers``, referenced from the responses they are on."""


def _header_ref(name: str) -> dict[str, str]:
    return {"$ref": f"#/components/headers/{name}"}


def _complete(schema: dict[str, Any], key_required: bool) -> None:
    """Add what FastAPI's document lacks for generated clients (see the module docstring)."""
    components = schema.setdefault("components", {})
    models = components.setdefault("schemas", {})
    if "ProblemOut" not in models:
        js = ProblemOut.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in js.pop("$defs", {}).items():
            models.setdefault(name, sub)
        models["ProblemOut"] = js
    components["securitySchemes"] = SECURITY_SCHEMES
    components["headers"] = RESPONSE_HEADERS
    # without a key configured the API is open: the empty requirement says "or none"
    security: list[dict[str, list[str]]] = [{name: []} for name in SECURITY_SCHEMES]
    if not key_required:
        security.append({})
    for path, item in schema.get("paths", {}).items():
        for method, operation in item.items():
            answers: dict[str, dict[str, Any]] = operation["responses"]
            if "requestBody" not in operation:
                # no body, so neither too large nor invalid (the 422 of a path parameter is
                # FastAPI's default; every parameter of these operations is a plain string)
                answers.pop("413", None)
                answers.pop("422", None)
            if path == "/v1" or path.startswith("/v1/"):
                operation["security"] = security
            for status, answer in answers.items():
                headers = answer.setdefault("headers", {})
                headers["X-Request-ID"] = _header_ref("X-Request-ID")
                if status == "201":
                    headers["Location"] = _header_ref("Location")
                if status == "401":
                    headers["WWW-Authenticate"] = _header_ref("WWW-Authenticate")
                if status == "503" and PROBLEM_MEDIA_TYPE in answer.get("content", {}):
                    headers["Retry-After"] = _header_ref("Retry-After")
                if method == "head":
                    answer.pop("content", None)  # the GET's headers, never a body


def _install_openapi(app: FastAPI, key_required: bool) -> None:
    """The app's OpenAPI document, built once: FastAPI's, completed by ``_complete``."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            _complete(schema, key_required)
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


class StartupFailed(RuntimeError):
    """The service did not start (its log says why: a worker that could not start, ...)."""


def serve(
    host: str = "127.0.0.1",
    port: int = 8000,
    *,
    settings: Settings | None = None,
    sock: socket.socket | None = None,
) -> None:
    """Run the service under uvicorn until interrupted (``roadheader serve``).

    ``sock``, a socket already bound to ``host:port``, is served instead of binding one after
    the start (the CLI binds first, so that a port in use is an error before anything starts);
    ``settings`` default to the environment's. Raises StoreUnavailable when the database cannot
    be opened and StartupFailed when the start fails later.
    """
    import uvicorn

    settings = settings or load_settings()
    configure_logging(settings.log_level)
    config = uvicorn.Config(
        create_app(settings), host=host, port=port, log_config=None, access_log=False
    )
    server = uvicorn.Server(config)
    if sock is not None:  # uvicorn says where it listens only when it binds the socket itself
        log.info("listening on http://%s:%d", host, sock.getsockname()[1])
    try:
        server.run(sockets=None if sock is None else [sock])
    except KeyboardInterrupt:  # Ctrl-C: uvicorn has shut down, and re-raises the signal
        pass
    except SystemExit as exc:  # uvicorn exits 3 when the lifespan or the bind fails
        raise StartupFailed("the service did not start; its log above says why") from exc
    if not server.started:
        raise StartupFailed("the service did not start; its log above says why")
