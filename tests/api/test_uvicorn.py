"""The service as it is deployed: ``uvicorn api.main:app`` in a process of its own, on loopback.

What an in-process test cannot show: the typed client over real HTTP; ``kill -9`` of the server
in the middle of a session, its worker processes going with it, and a restart on the same SQLite
file that continues the session exactly (the whole history, every answer, the stored filter
state) as a run that was never interrupted; idempotent retries across the restart; and sessions
driven at the same time by several clients that do not mix.

Every server is started with ``sys.executable -m uvicorn --fd`` on a socket bound to a port of
127.0.0.1 that the kernel chose (``listening_socket``), with one solver worker and its own
database file, and is always ended (SIGKILL of its process group if it does not stop) by the
fixture that started it. Every wait is bounded.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import suppress
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from api.client import AsyncRoadheaderClient, ProblemError, RoadheaderClient
from planner.model.vehicle import Vehicle
from planner.sim.plant import NoiseModel, Plant
from tests.api.conftest import (
    PLAN_BODY,
    TRACKING_PLAN_REQUEST,
    WORKED_START,
    pose_json,
)
from tests.servers import listening_socket

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 90.0  # a cold start: imports, the fork server, one worker warming up
STEP_S = 300.0  # the default step duration [s]
SESSION_BODY: dict[str, Any] = {
    "plan_request": TRACKING_PLAN_REQUEST,
    "filter": {"kind": "svd-ukf"},
}
VOLATILE = {"session_id", "plan_id", "created_at", "updated_at", "recorded_at", "solve_time_ms"}
"""What legitimately differs between two runs of the same session: ids, clocks, solve times."""


# --- processes -----------------------------------------------------------------------------


def _children() -> dict[int, list[int]]:
    """Every live process's children, from /proc (zombies left out: they are gone)."""
    out: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields[0] == "Z":
            continue
        out.setdefault(int(fields[1]), []).append(int(entry))
    return out


def _descendants(pid: int) -> set[int]:
    children = _children()
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pids: set[int]) -> set[int]:
    live = {p for ps in _children().values() for p in ps}
    return pids & live


class Server:
    """One ``uvicorn api.main:app`` process on a database file."""

    def __init__(self, database: Path, log: Path, **extra_env: str) -> None:
        self.database = database
        env = {
            **os.environ,
            "ROADHEADER_DATABASE_PATH": str(database),
            "ROADHEADER_SOLVER_WORKERS": "1",
            "ROADHEADER_WARM_STEPS": "[20]",
            "ROADHEADER_LOG_LEVEL": "WARNING",
        }
        env.pop("ROADHEADER_API_KEY", None)
        env.update(extra_env)
        self._log = log.open("ab")
        with listening_socket() as sock:  # the server keeps its own copy of the socket
            self.port = int(sock.getsockname()[1])
            self.url = f"http://127.0.0.1:{self.port}"
            fd = sock.fileno()
            self.process = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "api.main:app", "--fd", str(fd)],
                cwd=REPO,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                pass_fds=(fd,),
                start_new_session=True,  # its own process group: the finalizer can end all of it
            )
        self.pid = self.process.pid

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Until /livez answers and then /readyz is 200 (a warm worker), within the timeout."""
        deadline = time.monotonic() + timeout_s
        with httpx.Client(base_url=self.url, timeout=2.0) as http:
            for path in ("/livez", "/readyz"):
                while True:
                    if self.process.poll() is not None:
                        raise RuntimeError(
                            f"uvicorn exited with {self.process.returncode}:\n{self.log_tail()}"
                        )
                    status = None
                    with suppress(httpx.TransportError):
                        status = http.get(path).status_code
                    if status == 200:
                        break
                    if status is not None and status >= 500 and path == "/livez":
                        raise RuntimeError(f"/livez answered {status}:\n{self.log_tail()}")
                    if time.monotonic() > deadline:
                        raise TimeoutError(
                            f"{self.url}{path} did not answer 200 in {timeout_s} s:\n"
                            + self.log_tail()
                        )
                    time.sleep(0.05)

    def log_tail(self, chars: int = 4000) -> str:
        """The end of the server's log (stdout and stderr)."""
        self._log.flush()
        return Path(self._log.name).read_text(errors="replace")[-chars:]

    def kill9(self, timeout_s: float = 15.0) -> set[int]:
        """SIGKILL the uvicorn process; returns its former descendants still alive after
        ``timeout_s`` (the workers watch the server and exit on their own)."""
        descendants = _descendants(self.pid)
        assert descendants, "the server has no worker processes"
        os.kill(self.pid, signal.SIGKILL)
        self.process.wait(timeout=10.0)
        deadline = time.monotonic() + timeout_s
        while _alive(descendants) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _alive(descendants)
        self._kill_group()
        return left

    def stop(self, timeout_s: float = 30.0) -> None:
        """SIGTERM and wait; SIGKILL of the whole process group if it does not end in time."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self._kill_group()
                self.process.wait(timeout=10.0)
        self._kill_group()
        self._log.close()

    def _kill_group(self) -> None:
        with suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)  # the group this server's Popen created


@pytest.fixture
def servers(tmp_path: Path) -> Iterator[Callable[[Path], Server]]:
    """Starts ready servers on database files; ends every one it started."""
    started: list[Server] = []

    def start(database: Path) -> Server:
        server = Server(database, tmp_path / "uvicorn.log")
        started.append(server)
        server.wait_ready()
        return server

    yield start
    for server in started:
        server.stop()


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One server for the tests that need no restart."""
    directory = tmp_path_factory.mktemp("uvicorn")
    server = Server(directory / "roadheader.sqlite3", directory / "uvicorn.log")
    try:
        server.wait_ready()
        yield server
    finally:
        server.stop()


# --- sessions ------------------------------------------------------------------------------


def _comparable(data: Any) -> Any:
    """``data`` without the ``VOLATILE`` keys, at any depth."""
    if isinstance(data, dict):
        return {k: _comparable(v) for k, v in data.items() if k not in VOLATILE}
    if isinstance(data, list):
        return [_comparable(v) for v in data]
    return data


def _plant(seed: int) -> Plant:
    start = np.array([WORKED_START["x_m"], WORKED_START["y_m"], math.radians(95.0)])
    return Plant(start, Vehicle(), NoiseModel(), seed=seed)


class Driver:
    """One session against its own seeded plant: measure, send, drive the plant by the answer."""

    def __init__(self, http: httpx.Client, session_id: str, seed: int) -> None:
        self.http = http
        self.session_id = session_id
        self.plant = _plant(seed)
        self.sequence = 0
        self.answers: list[bytes] = []
        self.bodies: list[dict[str, Any]] = []
        self.history: dict[str, Any] = {}

    @property
    def url(self) -> str:
        return f"/v1/sessions/{self.session_id}/measurements"

    def next_body(self) -> dict[str, Any]:
        """The next measurement of the plant (not sent yet)."""
        return {"sequence": self.sequence + 1, "pose": pose_json(self.plant.measure())}

    def accept(self, body: dict[str, Any], content: bytes) -> None:
        """Record the answer to ``body`` and drive the plant by its command."""
        answer = json.loads(content)
        assert answer["sequence"] == body["sequence"]
        self.sequence = body["sequence"]
        self.bodies.append(body)
        self.answers.append(content)
        ws = answer["command"]["wheel_speeds"]
        self.plant.step(ws["left_rad_s"] * STEP_S, ws["right_rad_s"] * STEP_S)

    def send(self, body: dict[str, Any]) -> bytes:
        response = self.http.post(self.url, json=body)
        assert response.status_code == 200, response.text
        return response.content

    def drive(self, steps: int) -> None:
        for _ in range(steps):
            body = self.next_body()
            self.accept(body, self.send(body))
            if json.loads(self.answers[-1])["status"] != "executing":
                break


def _create(http: httpx.Client) -> str:
    response = http.post("/v1/sessions", json=SESSION_BODY)
    assert response.status_code == 201, response.text
    return str(response.json()["session_id"])


def _session(http: httpx.Client, session_id: str) -> dict[str, Any]:
    response = http.get(f"/v1/sessions/{session_id}")
    assert response.status_code == 200, response.text
    data: dict[str, Any] = response.json()
    return data


def _stored_state(database: Path, session_id: str) -> dict[str, Any]:
    """The tracker state the store holds for the session (filter mean and covariance too)."""
    with sqlite3.connect(f"file:{database}?mode=ro", uri=True) as conn:
        row = conn.execute(
            "SELECT state_json FROM sessions WHERE session_id = ?", (session_id,)
        ).fetchone()
    assert row is not None
    state: dict[str, Any] = json.loads(row[0])
    return state


def _http(server: Server) -> httpx.Client:
    return httpx.Client(base_url=server.url, timeout=60.0)


# --- tests ---------------------------------------------------------------------------------


def test_the_typed_clients_work_end_to_end(shared: Server) -> None:
    with RoadheaderClient(shared.url) as client:
        assert client.livez().status == "alive"
        assert client.readyz().status == "ready"
        plan = client.plan(PLAN_BODY)
        assert plan.metrics.transition_steps > 0
        assert plan.steps[0].section == "transition"
        assert plan.swept_region.type in {"Polygon", "MultiPolygon"}
        assert client.plan(PLAN_BODY, planner="arc").planner == "arc"
        compared = client.compare(
            {
                "base": PLAN_BODY,
                "variants": [{"name": "optimal"}, {"name": "arc", "planner": "arc"}],
            }
        )
        assert [row.name for row in compared.rows] == ["optimal", "arc"]
        assert compared.rows[0].metrics == plan.metrics

        created = client.create_session(SESSION_BODY)
        assert (created.status, created.next_sequence) == ("executing", 1)
        first = client.send_measurement(created.session_id, 1, WORKED_START)
        assert first.sequence == 1 and first.status == "executing"
        assert client.send_measurement(created.session_id, 1, WORKED_START) == first
        with pytest.raises(ProblemError) as conflict:
            client.send_measurement(created.session_id, 3, WORKED_START)
        assert (conflict.value.status, conflict.value.kind) == (409, "sequence-conflict")
        session = client.get_session(created.session_id)
        assert [h.response for h in session.history] == [first]
        assert client.cancel_session(created.session_id).status == "cancelled"
        with pytest.raises(ProblemError) as missing:
            client.get_session("ses-unknown")
        assert (missing.value.status, missing.value.kind) == (404, "session-not-found")

        run = client.simulate({"plan_request": TRACKING_PLAN_REQUEST, "max_steps": 5, "seed": 1})
        assert len(run.steps) == 5

    async def async_calls() -> None:
        async with AsyncRoadheaderClient(shared.url) as client:
            assert (await client.livez()).status == "alive"
            again = await client.plan(PLAN_BODY)
            assert again.metrics == plan.metrics  # the same request, the same plan
            sid = (await client.create_session(SESSION_BODY)).session_id
            answer = await client.send_measurement(sid, 1, WORKED_START)
            assert answer == first  # a session of the same body answers the same pose alike

    asyncio.run(async_calls())


KILLS = ((4, None), (5, 0.002))
"""The kills of the session: after so many more accepted measurements, with the next one not
sent (None) or sent that many seconds before the SIGKILL (in flight: stored or not, the server
dies before it answers)."""
TOTAL = 14


def test_kill_9_mid_session_then_restart_continues_exactly(
    servers: Callable[[Path], Server], tmp_path: Path
) -> None:
    """A session on one file, its server SIGKILLed twice (idle, then with a measurement in
    flight) and restarted on the same file each time, against the same session on a fresh file
    whose server is never interrupted: every answer, the whole history (GET) and the stored
    tracker state (filter mean and covariance included) are identical."""
    seed = 5
    reference_db = tmp_path / "reference.sqlite3"
    reference_server = servers(reference_db)
    with _http(reference_server) as http:
        reference = Driver(http, _create(http), seed)
        reference.drive(TOTAL)
        assert reference.sequence == TOTAL, "the reference session ended early"
        reference_history = _session(http, reference.session_id)
    reference_server.stop()

    database = tmp_path / "killed.sqlite3"
    server = servers(database)
    with _http(server) as http:
        run = Driver(http, _create(http), seed)
    for more, delay in KILLS:
        with _http(server) as http:
            run.http = http
            run.drive(more)
            pending = None
            if delay is not None:
                pending = run.next_body()
                thread = threading.Thread(target=_post_quietly, args=(http, run.url, pending))
                thread.start()
                time.sleep(delay)
            leftovers = server.kill9()
            if pending is not None:
                thread.join(timeout=30.0)
                assert not thread.is_alive()
        assert leftovers == set(), f"worker processes outlived the killed server: {leftovers}"
        server = servers(database)
        with _http(server) as http:
            run.http = http
            _check_the_ledger_after_a_restart(run, pending)
            if pending is not None:  # sent again: the stored answer, or accepted now
                run.accept(pending, run.send(pending))
    with _http(server) as http:
        run.http = http
        run.drive(TOTAL - run.sequence)
        history = _session(http, run.session_id)

    assert run.bodies == reference.bodies  # the plants got the same commands all along
    assert [_comparable(json.loads(a)) for a in run.answers] == [
        _comparable(json.loads(a)) for a in reference.answers
    ]
    assert len(history["history"]) == TOTAL
    assert history["next_sequence"] == TOTAL + 1
    assert _comparable(history) == _comparable(reference_history)
    assert _stored_state(database, run.session_id) == _stored_state(
        reference_db, reference.session_id
    )


def _check_the_ledger_after_a_restart(run: Driver, pending: dict[str, Any] | None) -> None:
    """No accepted measurement lost; a retry is the stored answer byte for byte and does not
    advance; the same sequence with another body is 409."""
    http = run.http
    accepted = run.sequence
    session = _session(http, run.session_id)
    stored_in_flight = session["next_sequence"] == accepted + 2
    assert session["next_sequence"] == accepted + 1 or (pending is not None and stored_in_flight)
    answers = [json.loads(a) for a in run.answers]
    assert [h["response"] for h in session["history"][:accepted]] == answers
    last = http.post(run.url, json=run.bodies[-1])
    assert last.status_code == 200
    assert last.content == run.answers[-1]
    other = dict(run.bodies[-1], pose=dict(run.bodies[-1]["pose"], x_m=9.0))
    conflict = http.post(run.url, json=other)
    assert conflict.status_code == 409
    assert conflict.headers["content-type"].startswith("application/problem+json")
    assert (conflict.json()["expected"], conflict.json()["got"]) == (
        session["next_sequence"],
        accepted,
    )
    assert _session(http, run.session_id)["next_sequence"] == session["next_sequence"]


def _post_quietly(http: httpx.Client, url: str, body: dict[str, Any]) -> None:
    with suppress(httpx.TransportError):
        http.post(url, json=body)


def test_parallel_sessions_do_not_mix(shared: Server) -> None:
    """Four sessions driven at once by four threads (a client and a seeded plant each) get the
    answers that the same four sessions get when driven one after another."""
    seeds, steps = (11, 12, 13, 14), 10

    def drive(seed: int) -> Driver:
        with _http(shared) as http:
            driver = Driver(http, _create(http), seed)
            driver.drive(steps)
            driver.history = _session(http, driver.session_id)
            return driver

    one_by_one = [drive(seed) for seed in seeds]
    results: dict[int, Driver] = {}
    errors: list[BaseException] = []

    def worker(seed: int) -> None:
        try:
            results[seed] = drive(seed)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(seed,)) for seed in seeds]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120.0)
    assert not any(t.is_alive() for t in threads)
    assert errors == []
    for seed, alone in zip(seeds, one_by_one, strict=True):
        together = results[seed]
        assert len(together.answers) == len(alone.answers) == steps
        assert together.bodies == alone.bodies
        assert [_comparable(json.loads(a)) for a in together.answers] == [
            _comparable(json.loads(a)) for a in alone.answers
        ]
        assert _comparable(together.history) == _comparable(alone.history)
        assert _stored_state(shared.database, together.session_id) == _stored_state(
            shared.database, alone.session_id
        )
    # and the sessions differ from each other: the plants do, so mixing them up would show
    assert len({a.bodies[-1]["pose"]["x_m"] for a in one_by_one}) == len(seeds)


def test_a_client_that_disconnects_mid_body_is_499_not_500(shared: Server) -> None:
    """A client that sends half a body and hangs up is counted as 499 (client closed request):
    not a server error, and nothing in the log as one."""
    head = (
        b"POST /v1/plans HTTP/1.1\r\nHost: roadheader\r\nContent-Type: application/json\r\n"
        b"Content-Length: 1000\r\n\r\n"
    )
    for _ in range(2):
        with socket.create_connection(("127.0.0.1", shared.port), timeout=5.0) as s:
            s.sendall(head + b'{"start": {"x_m": 0.8,')
            s.shutdown(socket.SHUT_WR)  # hang up: the rest of the body never comes
            assert s.recv(1) == b""  # the server closed its side, answering nothing
    line = 'roadheader_http_requests_total{method="POST",route="unmatched",status="499"} 2.0'
    deadline = time.monotonic() + 10.0
    with httpx.Client(base_url=shared.url, timeout=5.0) as http:
        while line not in (text := http.get("/metrics").text):
            assert time.monotonic() < deadline, text
            time.sleep(0.05)
    assert 'status="500"' not in text
    assert "unhandled error" not in shared.log_tail()


def test_a_blank_api_key_stops_the_server_with_one_line(tmp_path: Path) -> None:
    """``ROADHEADER_API_KEY=" "`` used to open the API silently: the server refuses to start
    and says why in one line."""
    server = Server(tmp_path / "db.sqlite3", tmp_path / "uvicorn.log", ROADHEADER_API_KEY=" ")
    try:
        assert server.process.wait(timeout=START_TIMEOUT_S) == 3  # uvicorn: startup failed
        log = server.log_tail()
        lines = [ln for ln in log.splitlines() if "ROADHEADER_API_KEY" in ln]
        assert lines and "unset it to run without a key" in lines[0], log
    finally:
        server.stop()
