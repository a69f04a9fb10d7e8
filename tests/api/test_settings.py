"""Settings come from ROADHEADER_* only; an API key is stripped, and a blank one is refused."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from api.cli import main as cli_main
from api.main import create_app
from api.settings import SettingsError, load_settings
from tests.api.conftest import BASE_URL, PLAN_BODY, running, settings_for


@pytest.mark.parametrize("blank", ["", "  ", "\n", " \t "])
def test_a_blank_api_key_refuses_to_start(monkeypatch: pytest.MonkeyPatch, blank: str) -> None:
    # an empty key used to open the API silently; unset is the only way to run without one
    monkeypatch.setenv("ROADHEADER_API_KEY", blank)
    with pytest.raises(SettingsError) as info:
        load_settings()
    message = str(info.value)
    assert "\n" not in message
    assert "ROADHEADER_API_KEY" in message and "unset it" in message


def test_serve_with_a_blank_key_exits_with_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("ROADHEADER_API_KEY", " ")
    assert cli_main(["serve", "--port", "8999"]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ROADHEADER_API_KEY" in err, err


def test_an_unset_api_key_means_no_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROADHEADER_API_KEY", raising=False)
    assert load_settings().api_key is None


def test_a_key_with_surrounding_whitespace_is_stripped(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROADHEADER_API_KEY", "  s3cret\n")
    key = load_settings().api_key
    assert key is not None and key.get_secret_value() == "s3cret"


@pytest.mark.anyio
async def test_a_pasted_key_with_a_newline_still_lets_its_holder_in(tmp_path: Path) -> None:
    app = create_app(settings_for(tmp_path, api_key="s3cret\n", warm_steps=()))
    async with running(app) as client:
        http = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url=BASE_URL)
        async with http:
            ok = await http.post(
                "/v1/plans",
                params={"planner": "arc"},
                json=PLAN_BODY,
                headers={"X-API-Key": "s3cret"},
            )
            assert ok.status_code == 200, ok.text
            assert (await http.post("/v1/plans", json=PLAN_BODY)).status_code == 401
        assert (await client.livez()).status == "alive"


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
