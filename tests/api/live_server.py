"""A real ``uvicorn api.main:app`` for a test module: on a loopback port the kernel chose
(``listening_socket`` and ``--fd``), its own SQLite file, one solver worker, ready before it is
handed out, and always ended (terminate, then kill) by the context that started it."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from tests.servers import listening_socket

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 120.0  # imports, the fork server and a worker warming up, on a loaded machine


@contextmanager
def uvicorn_server(directory: Path, **settings: str) -> Iterator[str]:
    """Serve with ``ROADHEADER_<NAME>=value`` for each of ``settings``; yields the base URL."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADHEADER_")}
    env.update(
        ROADHEADER_DATABASE_PATH=str(directory / "roadheader.sqlite3"),
        ROADHEADER_SOLVER_WORKERS="1",
        ROADHEADER_LOG_LEVEL="WARNING",
        # budgets for a loaded machine, as tests.api.conftest.settings_for gives them: a bend
        # with zones is a minute of solver builds there, and requests queue behind it
        ROADHEADER_SOLVE_TIMEOUT_S="120",
        ROADHEADER_WORKER_START_TIMEOUT_S="600",
        ROADHEADER_QUEUE_WAIT_S="600",
    )
    env.update({f"ROADHEADER_{name.upper()}": value for name, value in settings.items()})
    log_path = directory / "server.log"
    with log_path.open("wb") as log, listening_socket() as sock:
        base = f"http://127.0.0.1:{sock.getsockname()[1]}"
        fd = sock.fileno()
        command = [sys.executable, "-m", "uvicorn", "api.main:app", "--fd", str(fd)]
        proc = subprocess.Popen(
            [*command, "--log-level", "warning"],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            pass_fds=(fd,),
        )
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if proc.poll() is not None:
                pytest.fail(f"uvicorn exited ({proc.returncode}):\n{log_path.read_text()[-3000:]}")
            try:
                if httpx.get(f"{base}/readyz", timeout=2.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"uvicorn did not become ready:\n{log_path.read_text()[-3000:]}")
            time.sleep(0.2)
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
