"""Which ledger a service opens: ``ROADHEADER_DATABASE_URL`` (validated, never shown with its
password) selects PostgreSQL; without it, the SQLite file of ``ROADHEADER_DATABASE_PATH``."""

from __future__ import annotations

from pathlib import Path

import pytest

from api.pg_store import PostgresSessionStore
from api.settings import Settings, SettingsError, load_settings
from api.sqlite_store import SQLiteSessionStore
from api.store_factory import open_store, store_description
from tests.postgres import PostgresServer

SECRET = "pa55-w0rd-xyz"


@pytest.mark.parametrize(
    "url",
    [
        f"postgresql://rh:{SECRET}@db.example:5432/ledger",
        f"postgres://rh:{SECRET}@db.example/ledger?sslmode=require",
        "postgresql:///ledger",  # the local socket, the user's own name
    ],
)
def test_postgresql_urls_are_accepted(monkeypatch: pytest.MonkeyPatch, url: str) -> None:
    monkeypatch.setenv("ROADHEADER_DATABASE_URL", f"  {url}\n")
    database_url = load_settings().database_url
    assert database_url is not None and database_url.get_secret_value() == url
    assert SECRET not in repr(load_settings())


@pytest.mark.parametrize(
    ("value", "says"),
    [
        (f"mysql://rh:{SECRET}@db/ledger", "got mysql://"),
        (f"sqlite:///{SECRET}.sqlite3", "got sqlite://"),
        ("/data/roadheader.sqlite3", "got no scheme"),
        (f"host=db password={SECRET}", "got no scheme"),
        (f"rh:{SECRET}@db://ledger", "got an unknown scheme"),
        (f"postgresql://rh:{SECRET}@db:notaport/ledger?x=%zz", "libpq"),
        ("  ", "unset it"),
    ],
)
def test_other_urls_are_refused_naming_the_setting_and_not_the_password(
    monkeypatch: pytest.MonkeyPatch, value: str, says: str
) -> None:
    monkeypatch.setenv("ROADHEADER_DATABASE_URL", value)
    with pytest.raises(SettingsError) as info:
        load_settings()
    message = str(info.value)
    assert "ROADHEADER_DATABASE_URL" in message and says in message, message
    assert SECRET not in message and "\n" not in message


def test_without_a_url_the_ledger_is_the_sqlite_file(tmp_path: Path) -> None:
    settings = Settings(database_path=tmp_path / "ledger.sqlite3", database_url=None)
    store = open_store(settings)
    try:
        assert isinstance(store, SQLiteSessionStore)
        assert (tmp_path / "ledger.sqlite3").exists()
    finally:
        store.close()
    assert store_description(settings) == f"sqlite {tmp_path / 'ledger.sqlite3'}"


def test_a_url_opens_postgresql_and_is_described_without_its_password(
    postgres: PostgresServer, tmp_path: Path
) -> None:
    settings = Settings(database_path=tmp_path / "unused.sqlite3", database_url=postgres.url())
    store = open_store(settings)
    try:
        assert isinstance(store, PostgresSessionStore)
        assert store.ping()
    finally:
        store.close()
    assert not (tmp_path / "unused.sqlite3").exists()
    description = store_description(settings)
    assert postgres.password not in description
    assert (
        description
        == f"postgresql user=postgres host=127.0.0.1 port={postgres.port} dbname=postgres"
    )
