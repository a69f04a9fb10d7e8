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
