"""``/docs`` (Swagger UI) and ``/redoc`` (ReDoc) work without a network.

In Chromium, headless, against a real uvicorn with an API key: the host resolver answers no name
and every request that is not to 127.0.0.1 goes to a proxy that is not there, so a page that
needed a CDN would render nothing. Each page must render every operation of the served schema
(Swagger UI's ``operations-<tag>-<operationId>`` blocks with their summaries, ReDoc's
``operation/<operationId>`` sections), and Chromium's own network log must show that the page
asked for nothing but the service's own URLs (ReDoc's sidebar logo on cdn.redoc.ly is refused by
the page's Content-Security-Policy before any request). In-process: the pages and their assets,
the policy, and that they stay open under an API key.

Chromium is found, skipped or required as in tests/api/test_viewer.py.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from api.routes_docs import ASSET_PREFIX, ASSETS
from tests.api.conftest import raw, service
from tests.api.live_server import uvicorn_server
from tests.api.test_viewer import BROWSER_REQUIRED, INSTALL_HINT, Node, parse_html, run_chromium

KEY = "d0cs-key"
OFFLINE_FLAGS = (
    "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
    "--proxy-server=http://127.0.0.1:9",  # loopback bypasses proxies; the rest finds none
    "--disable-features=AutofillServerCommunication",  # the browser's own, not the page's
)


@pytest.fixture(scope="module")
def chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path is not None:
            return path
    if BROWSER_REQUIRED:
        pytest.fail(f"headless Chromium is required here but not installed: {INSTALL_HINT}")
    pytest.skip(f"headless Chromium is not installed: {INSTALL_HINT}")


@pytest.fixture(scope="module")
def server(chromium: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with uvicorn_server(tmp_path_factory.mktemp("docs-server"), api_key=KEY) as base:
        yield base


@pytest.fixture(scope="module")
def operations(server: str) -> list[dict[str, Any]]:
    """Every operation of the served schema, with its path, method and tag."""
    schema = httpx.get(f"{server}/openapi.json", timeout=30.0).raise_for_status().json()
    return [
        {**op, "path": path, "method": method}
        for path, item in schema["paths"].items()
        for method, op in item.items()
    ]


def requested_urls(net_log: Path, site: str) -> list[str]:
    """The URLs the page (network isolation key ``site``) asked for, from Chromium's net log;
    the browser's own traffic (its time and account checks) has a key of its own."""
    text = net_log.read_text()
    try:
        data = json.loads(text)
    except json.JSONDecodeError:  # a log cut short at exit lacks its closing brackets
        data = json.loads(text.rstrip().rstrip(",") + "]}")
    names = {number: name for name, number in data["constants"]["logEventTypes"].items()}
    return [
        e["params"]["url"]
        for e in data["events"]
        if names.get(e["type"]) == "URL_REQUEST_START_JOB"
        and "url" in e.get("params", {})
        and e["params"].get("network_isolation_key", "").startswith(site)
    ]


def load_offline(chromium: str, tmp_path: Path, url: str) -> tuple[Node, list[str]]:
    """The DOM of ``url`` after the virtual-time budget, and every URL the page requested."""
    net_log = tmp_path / f"net-{len(list(tmp_path.iterdir()))}.json"
    dom = run_chromium(
        chromium, tmp_path, url, *OFFLINE_FLAGS, f"--log-net-log={net_log}", "--dump-dom"
    )
    return parse_html(dom), requested_urls(net_log, "http://127.0.0.1")


def _only_own(urls: list[str], server: str) -> None:
    assert urls, "the net log shows no request of the page"
    assert [u for u in urls if not u.startswith(server + "/")] == []


def test_swagger_ui_renders_every_operation_offline(
    chromium: str, server: str, operations: list[dict[str, Any]], tmp_path: Path
) -> None:
    page, urls = load_offline(chromium, tmp_path, f"{server}/docs")
    for op in operations:
        block = page.by_id(f"operations-{op['tags'][0]}-{op['operationId']}")
        assert op["summary"] in block.text(), op["operationId"]
    # the security schemes are there to fill in: the Authorize button
    assert [b for b in page.find_all("button") if "authorize" in b.classes()]
    _only_own(urls, server)
    assert f"{server}/openapi.json" in urls
    assert f"{server}{ASSET_PREFIX}/swagger-ui-bundle.js" in urls


def test_redoc_renders_every_operation_offline(
    chromium: str, server: str, operations: list[dict[str, Any]], tmp_path: Path
) -> None:
    page, urls = load_offline(chromium, tmp_path, f"{server}/redoc")
    for op in operations:
        sections = page.find_all(id=f"operation/{op['operationId']}")
        assert sections, op["operationId"]
        assert op["summary"] in sections[0].text(), op["operationId"]
    _only_own(urls, server)
    assert f"{server}{ASSET_PREFIX}/redoc.standalone.js" in urls


# --- in-process ----------------------------------------------------------------------------------


@pytest.mark.anyio
async def test_the_pages_and_their_assets_are_served_open_and_same_origin(tmp_path: Path) -> None:
    async with service(tmp_path, warm_steps=(), api_key=KEY) as client:
        http = raw(client)
        for path, asset in (("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")):
            response = await http.get(path)  # no key: the pages are open
            assert response.status_code == 200, path
            assert response.headers["content-type"] == "text/html; charset=utf-8"
            assert f"{ASSET_PREFIX}/{asset}" in response.text
            assert "http://" not in response.text and "https://" not in response.text, path
            policy = response.headers["content-security-policy"]
            assert "default-src 'none'" in policy and "connect-src 'self'" in policy
            assert "img-src 'self' data:;" in policy  # no image from another origin
        assert "'sha256-" in (await http.get("/docs")).headers["content-security-policy"]
        for name, media_type in ASSETS.items():
            response = await http.get(f"{ASSET_PREFIX}/{name}")
            assert response.status_code == 200, name
            assert response.headers["content-type"] == media_type
            assert len(response.content) > 1000, name
        # FastAPI's CDN pages are gone, and so is its OAuth2 redirect page
        assert (await http.get("/docs/oauth2-redirect")).status_code == 404
