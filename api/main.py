"""The HTTP service: ``create_app(settings)`` builds it; ``api.main:app`` serves it under uvicorn.

``uvicorn api.main:app`` needs a module-level ASGI app, but the settings must not be read at
import (docs/style: no settings object built at import). ``app`` is therefore a small lazy ASGI
callable: the first ASGI event (uvicorn's lifespan startup) builds ``create_app(load_settings())``
and every later event goes to that app. ``uvicorn --factory api.main:app_from_env`` is the
equivalent with uvicorn's own factory support, and ``serve()`` (``roadheader serve``) starts it
programmatically.

The edge, outermost first: the middleware of ``api.middleware`` (request context, the API key,
the body-size limit); then FastAPI's routing, one router per resource (``api.routes_*``), and the
problem handlers of ``api.problems``. Logs are ``api.logs``'.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.types import Receive, Scope, Send

from api import (
    problems,
    routes_health,
    routes_plans,
    routes_sessions,
    routes_simulations,
    routes_viewer,
)
from api.logs import configure_logging
from api.middleware import ApiKeyGuard, BodyLimit, RequestContext
from api.routes_health import Metrics
from api.schemas import ProblemOut
from api.sessions import SessionService
from api.settings import Settings, load_settings
from api.sqlite_store import SQLiteSessionStore
from api.workers import WorkerPool

log = logging.getLogger("api")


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
