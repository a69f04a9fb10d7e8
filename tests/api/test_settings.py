"""Settings come from ROADHEADER_* only, and an empty API key does not switch the guard on."""

from __future__ import annotations

import pytest

from api.settings import load_settings


def test_an_empty_api_key_means_no_key(monkeypatch: pytest.MonkeyPatch) -> None:
    # with the guard on and an empty key, an empty X-API-Key header would get in
    monkeypatch.setenv("ROADHEADER_API_KEY", "  ")
    assert load_settings().api_key is None


def test_a_key_and_the_database_path_come_from_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: object
) -> None:
    monkeypatch.setenv("ROADHEADER_API_KEY", "s3cret")
    monkeypatch.setenv("ROADHEADER_DATABASE_PATH", "/tmp/x.sqlite3")
    s = load_settings()
    assert s.api_key is not None and s.api_key.get_secret_value() == "s3cret"
    assert str(s.database_path) == "/tmp/x.sqlite3"


def test_bad_settings_fail_the_start_instead_of_serving_500s(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import asyncio

    from api.main import LazyApp

    monkeypatch.setenv("ROADHEADER_SOLVER_WORKERS", "0")  # below the minimum of 1
    sent: list[dict[str, object]] = []

    async def receive() -> dict[str, object]:
        return {"type": "lifespan.startup"}

    async def send(message: dict[str, object]) -> None:
        sent.append(message)

    asyncio.run(LazyApp()({"type": "lifespan"}, receive, send))  # type: ignore[arg-type]
    assert sent and sent[0]["type"] == "lifespan.startup.failed"
    assert "solver_workers" in str(sent[0]["message"])
