"""The edge's ASGI middleware, outermost first: request context (request id, access log,
metrics, last-resort 500, 499 for a client that went away), the API key, the body-size limit.

``create_app`` stacks them around FastAPI's routing; each answers its own refusals as problem
details (``api.problems``) without reaching the routes.
"""

from __future__ import annotations

import hmac
import logging
import re
import time
import uuid
from collections.abc import Iterable, Iterator
from typing import Any

from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api.problems import REQUEST_ID, problem, problem_response
from api.routes_health import Metrics
from api.schemas import ProblemOut

log = logging.getLogger("api")
access_log = logging.getLogger("api.access")

CLIENT_CLOSED_REQUEST = 499
"""Status logged and counted for a request whose client went away before the answer (nginx's
499); nothing is sent, and it is not a server error."""

_REQUEST_ID_OK = re.compile(r"^[A-Za-z0-9._:/+=-]{1,128}$")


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


def _leaves(routes: Iterable[Any]) -> Iterator[Any]:
    """The routes, those of included routers in their place (FastAPI keeps an included router
    as one entry; its routes keep their full paths)."""
    for route in routes:
        included = getattr(getattr(route, "original_router", None), "routes", None)
        if included is None:
            yield route
        else:
            yield from _leaves(included)


def _matching(routes: Iterable[Any], scope: Scope) -> str | None:
    """The path template of the route that takes ``scope`` (or only its path), if any."""
    partial = None
    for route in _leaves(routes):
        match, _ = route.matches(scope)
        if match is Match.FULL:
            return str(route.path)
        if match is Match.PARTIAL and partial is None:
            partial = str(route.path)
    return partial


def route_template(scope: Scope, status: int) -> str:
    """The route template a request is counted and logged under, else ``"unmatched"``.

    The routing records the route it ran (``scope["route"]``). An answer given before the
    routing (a 413 of ``BodyLimit``, a 401 of ``ApiKeyGuard``) is matched here against the
    app's routes, and a redirect of the routing (``/viewer/`` to ``/viewer``) is counted under
    the route it redirects to. A client that hung up before the routing (mid-body, a 499) got
    no answer from any route and stays ``unmatched``.
    """
    path = getattr(scope.get("route"), "path", None)
    if path:
        return str(path)
    if status == CLIENT_CLOSED_REQUEST:
        return "unmatched"
    routes = getattr(getattr(scope.get("app"), "router", None), "routes", None)
    if routes is None:
        return "unmatched"
    found = _matching(routes, scope)
    requested = str(scope.get("path", ""))
    if found is None and 300 <= status < 400 and requested not in ("", "/"):
        other = requested.rstrip("/") if requested.endswith("/") else requested + "/"
        found = _matching(routes, {**scope, "path": other})
    return found or "unmatched"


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
            route = route_template(scope, status)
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
