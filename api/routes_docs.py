"""``GET /docs`` (Swagger UI) and ``GET /redoc`` (ReDoc), served without a network.

FastAPI's own pages load Swagger UI and ReDoc from a CDN, which a mine network cannot reach. These
pages load them from the service itself: the scripts, the style sheet and the favicon are the files
the ``fastapi-offline`` wheel ships (Swagger UI 5 and ReDoc 2, their licences in the bundles'
headers), read from the installed package on first use and answered under ``/docs/assets/``.
Swagger UI's validator badge (an image from validator.swagger.io) is switched off and ReDoc goes
without Google Fonts; and each page's Content-Security-Policy lets the browser reach its own
origin only, so nothing a bundle might still name elsewhere (ReDoc's sidebar shows a logo from
cdn.redoc.ly) is even requested: it is refused in the browser, offline or not. Swagger UI's one
inline script (its configuration) is allowed by its hash, computed per answer.

The pages sit outside ``/v1`` and so stay open under an API key, as ``/openapi.json`` does.
"""

from __future__ import annotations

import base64
import hashlib
import re
from functools import cache
from importlib import resources
from typing import Any

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from starlette.responses import HTMLResponse, Response

ASSETS: dict[str, str] = {
    "swagger-ui-bundle.js": "text/javascript; charset=utf-8",
    "swagger-ui.css": "text/css; charset=utf-8",
    "redoc.standalone.js": "text/javascript; charset=utf-8",
    "favicon.png": "image/png",
}
"""The files of ``fastapi_offline/static`` the pages load, and their media types."""

ASSET_PREFIX = "/docs/assets"

SWAGGER_UI_PARAMETERS: dict[str, Any] = {
    "validatorUrl": None,  # no badge: it is an image fetched from validator.swagger.io
    "persistAuthorization": True,  # the API key typed into "Authorize" survives a reload
}

HEADERS = {"X-Content-Type-Options": "nosniff", "Cache-Control": "public, max-age=3600"}

_CSP = (
    "default-src 'none'; script-src 'self'{scripts}; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; font-src 'self' data:; connect-src 'self'; worker-src 'self' blob:; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
"""Own origin only. Both UIs set inline styles; ReDoc runs its search in a blob: worker."""

_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)


def _with_csp(page: HTMLResponse) -> HTMLResponse:
    """``page`` with the policy above, its inline scripts allowed by their SHA-256."""
    hashes = [
        base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()
        for script in _INLINE_SCRIPT.findall(bytes(page.body).decode())
    ]
    scripts = "".join(f" 'sha256-{h}'" for h in hashes)
    page.headers["Content-Security-Policy"] = _CSP.format(scripts=scripts)
    page.headers["X-Content-Type-Options"] = "nosniff"
    page.headers["Referrer-Policy"] = "no-referrer"
    return page


@cache
def read_asset(name: str) -> bytes:
    """The bytes of ``name`` from the installed ``fastapi_offline`` package (read once)."""
    return resources.files("fastapi_offline").joinpath("static", name).read_bytes()


def build(title: str, openapi_url: str, swagger_ui_parameters: dict[str, Any] | None) -> APIRouter:
    """The two pages and their assets, for the app titled ``title`` serving ``openapi_url``."""
    router = APIRouter(tags=["docs"], include_in_schema=False)
    parameters = {**(swagger_ui_parameters or {}), **SWAGGER_UI_PARAMETERS}

    def urls(request: Request) -> tuple[str, str]:
        root = str(request.scope.get("root_path", "")).rstrip("/")  # behind a path prefix
        return root + openapi_url, root + ASSET_PREFIX

    @router.get("/docs")
    async def swagger_ui(request: Request) -> HTMLResponse:
        spec, assets = urls(request)
        page = get_swagger_ui_html(
            openapi_url=spec,
            title=f"{title} - Swagger UI",
            swagger_js_url=f"{assets}/swagger-ui-bundle.js",
            swagger_css_url=f"{assets}/swagger-ui.css",
            swagger_favicon_url=f"{assets}/favicon.png",
            oauth2_redirect_url=None,
            swagger_ui_parameters=parameters,
        )
        return _with_csp(page)

    @router.get("/redoc")
    async def redoc(request: Request) -> HTMLResponse:
        spec, assets = urls(request)
        page = get_redoc_html(
            openapi_url=spec,
            title=f"{title} - ReDoc",
            redoc_js_url=f"{assets}/redoc.standalone.js",
            redoc_favicon_url=f"{assets}/favicon.png",
            with_google_fonts=False,
        )
        return _with_csp(page)

    def asset_route(name: str) -> None:
        async def asset() -> Response:
            return Response(read_asset(name), media_type=ASSETS[name], headers=HEADERS)

        router.add_api_route(f"{ASSET_PREFIX}/{name}", asset, methods=["GET"], name=f"docs-{name}")

    for name in ASSETS:
        asset_route(name)
    return router
