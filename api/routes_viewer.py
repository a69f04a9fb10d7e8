"""``GET /viewer``: the plan viewer, one static page drawn from the real API.

The page (``api/viewer/index.html`` with ``viewer.js`` and ``viewer.css``, no build step, no
third-party code) sends ``POST /v1/plans`` from the browser, same origin, and draws the answer as
inline SVG: the corridor and the centre line (the answer's ``corridor``, curved round a bend, with
its chainage every 5 m), the keep-out zones of the request, the path of P with the head and rear
loci, the swept region with the part outside the corridor (the derived area) highlighted, the
step table and the metrics. A roadway with bends and the zones are entered as JSON (two text
boxes). Query parameters prefill the form (``/viewer?x_m=0.8&y_m=0&heading_deg=95&submit=1``,
``roadway_json=...``, ``keep_out_json=...``); ``submit=1`` plans at once. The files ship as
package data and are read once, at router build.

The viewer is outside ``/v1`` and so open; with an API key configured the page sends the key the
user types as ``X-API-Key``.
"""

from __future__ import annotations

from importlib import resources

from fastapi import APIRouter
from starlette.responses import Response

ASSETS: dict[str, str] = {
    "index.html": "text/html; charset=utf-8",
    "viewer.js": "text/javascript; charset=utf-8",
    "viewer.css": "text/css; charset=utf-8",
}
"""The viewer's files in ``api/viewer`` and their media types."""

CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; "
    "img-src 'self' data:; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
"""The page loads only its own script and style and talks only to its own origin."""

HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}


def read_asset(name: str) -> bytes:
    """The bytes of ``api/viewer/<name>`` (from the installed package)."""
    return resources.files("api").joinpath("viewer", name).read_bytes()


def build() -> APIRouter:
    """The viewer's routes: the page at ``/viewer``, its script and style under ``/viewer/``."""
    router = APIRouter(tags=["viewer"], include_in_schema=False)
    files = {name: read_asset(name) for name in ASSETS}

    def answer(name: str) -> Response:
        return Response(files[name], media_type=ASSETS[name], headers=HEADERS)

    @router.api_route("/viewer", methods=["GET", "HEAD"])
    async def viewer_page() -> Response:
        """The plan viewer (relative links: its assets and the API resolve against /viewer)."""
        return answer("index.html")

    @router.api_route("/viewer/viewer.js", methods=["GET", "HEAD"])
    async def viewer_script() -> Response:
        return answer("viewer.js")

    @router.api_route("/viewer/viewer.css", methods=["GET", "HEAD"])
    async def viewer_style() -> Response:
        return answer("viewer.css")

    return router
