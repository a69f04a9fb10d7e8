"""Two ``uvicorn api.main:app`` processes on one PostgreSQL ledger behave as one service.

What a load balancer in front of two replicas does to a session: its measurements alternate
between the replicas (each step continues from the state the other stored: the answers are
those of the same session on one replica); the same measurement reaches both at once (applied
once: both get the one stored answer, or a different body gets 409); and one replica is
``kill -9``ed with a measurement in flight (no acknowledged measurement is lost, the retry on the
other replica gets the stored answer or is accepted now, and the session goes on there).

Both replicas are real processes (``tests/api/test_uvicorn.Server``: one solver and one tracking
worker each) on a schema of their own of the run's PostgreSQL server; they start together, once
for the module. The last test kills one of them.
"""

from __future__ import annotations

import json
import random
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from tests.api.test_uvicorn import (
    Driver,
    Server,
    _comparable,
    _create,
    _http,
    _session,
)
from tests.postgres import PostgresServer

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def replicas(
    postgres: PostgresServer, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[Server, Server]]:
    directory = tmp_path_factory.mktemp("replicas")
    url = postgres.fresh_ledger_url()
    started = [
        Server(directory / f"unused-{name}.sqlite3", directory / f"{name}.log",
               ROADHEADER_DATABASE_URL=url)
        for name in ("a", "b")
    ]  # fmt: skip
    try:
        for server in started:  # both start at once; then each is waited for
            server.wait_ready()
        yield started[0], started[1]
    finally:
        for server in started:
            server.stop()
    assert not list(directory.glob("unused-*")), "a replica opened SQLite, not the URL"


def _post_at_once(targets: list[tuple[Server, dict[str, Any]]], url: str) -> list[httpx.Response]:
    """POST each body to its server at the same moment (one thread and connection each)."""
    barrier = threading.Barrier(len(targets))
    answers: list[httpx.Response | None] = [None] * len(targets)

    def post(i: int) -> None:
        server, body = targets[i]
        with _http(server) as http:
            http.get("/livez")  # the connection is open before the race starts
            barrier.wait()
            answers[i] = http.post(url, json=body)

    threads = [threading.Thread(target=post, args=(i,)) for i in range(len(targets))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert all(a is not None for a in answers), "a request did not finish"
    return [a for a in answers if a is not None]


def test_a_session_alternating_between_replicas_is_the_session_on_one(
    replicas: tuple[Server, Server],
) -> None:
    a, b = replicas
    steps = 8
    with _http(a) as http_a, _http(b) as http_b:
        alternating = Driver(http_a, _create(http_b), seed=21)  # created on b, first step on a
        for k in range(steps):
            alternating.http = (http_a, http_b)[k % 2]
            body = alternating.next_body()
            alternating.accept(body, alternating.send(body))
        on_one = Driver(http_a, _create(http_a), seed=21)
        for body in alternating.bodies:
            on_one.accept(body, on_one.send(body))
        seen_by_a = _session(http_a, alternating.session_id)
        seen_by_b = _session(http_b, alternating.session_id)
    assert alternating.sequence == steps
    assert seen_by_a == seen_by_b
    assert seen_by_a["next_sequence"] == steps + 1
    assert [h["response"] for h in seen_by_a["history"]] == [
        json.loads(x) for x in alternating.answers
    ]
    assert [_comparable(json.loads(x)) for x in alternating.answers] == [
        _comparable(json.loads(x)) for x in on_one.answers
    ]


def test_the_same_sequence_posted_to_both_at_once_is_applied_once(
    replicas: tuple[Server, Server],
) -> None:
    a, b = replicas
    rounds = 4
    with _http(a) as http:
        run = Driver(http, _create(http), seed=22)
    for _ in range(rounds):
        body = run.next_body()
        both = _post_at_once([(a, body), (b, body)], run.url)
        assert [r.status_code for r in both] == [200, 200], [r.text for r in both]
        assert both[0].content == both[1].content  # one computed, the other the stored bytes
        run.accept(body, both[0].content)
    body = run.next_body()
    other = {**body, "pose": {**body["pose"], "x_m": body["pose"]["x_m"] + 0.01}}
    race = _post_at_once([(a, body), (b, other)], run.url)
    statuses = sorted(r.status_code for r in race)
    assert statuses == [200, 409], [r.text for r in race]
    winner = next(i for i, r in enumerate(race) if r.status_code == 200)
    loser = race[1 - winner].json()
    assert loser["type"].endswith("/sequence-conflict"), loser
    assert (loser["expected"], loser["got"]) == (rounds + 2, rounds + 1)
    with _http(b) as http:
        history = _session(http, run.session_id)["history"]
    assert [h["sequence"] for h in history] == list(range(1, rounds + 2))
    assert history[-1]["request"]["pose"] == (body, other)[winner]["pose"]


def test_readyz_and_the_logs_do_not_show_the_password(
    postgres: PostgresServer, replicas: tuple[Server, Server]
) -> None:
    for server in replicas:
        ready = httpx.get(f"{server.url}/readyz", timeout=10.0)
        assert ready.status_code == 200 and ready.json()["store"] is True
        assert postgres.password not in ready.text
        assert postgres.password not in server.log_tail(100_000)


def test_kill_9_of_a_replica_mid_session_loses_nothing_and_the_other_continues(
    replicas: tuple[Server, Server],
) -> None:
    """Runs last: replica b is killed."""
    a, b = replicas
    rng = random.Random(23)
    with _http(a) as http_a, _http(b) as http_b:
        run = Driver(http_a, _create(http_a), seed=23)
        for k in range(4):
            run.http = (http_a, http_b)[k % 2]
            body = run.next_body()
            run.accept(body, run.send(body))
        pending = run.next_body()
        acknowledged: list[httpx.Response] = []
        sending = threading.Event()

        def post() -> None:  # on b's connection, open since its last step
            sending.set()
            _post_quietly_into(http_b, run.url, pending, acknowledged)

        thread = threading.Thread(target=post)
        thread.start()
        assert sending.wait(timeout=10)
        time.sleep(rng.uniform(0.0, 0.03))  # in flight: stored or not when b dies
        leftovers = b.kill9()
        thread.join(timeout=30)
        assert not thread.is_alive()
        assert leftovers == set(), f"worker processes outlived the killed replica: {leftovers}"
        run.http = http_a
        retry = run.send(pending)  # the client retries on the replica that is left
        if acknowledged:  # b answered before it died: that answer is the stored one
            assert retry == acknowledged[0].content
        run.accept(pending, retry)
        for _ in range(3):
            body = run.next_body()
            run.accept(body, run.send(body))
        history = _session(http_a, run.session_id)
    assert run.sequence == 8
    assert [h["sequence"] for h in history["history"]] == list(range(1, 9))
    assert [h["response"] for h in history["history"]] == [json.loads(x) for x in run.answers]


def _post_quietly_into(
    http: httpx.Client, url: str, body: dict[str, Any], answers: list[httpx.Response]
) -> None:
    """POST and keep a 200 answer; a connection cut by the kill is no answer."""
    try:
        response = http.post(url, json=body)
    except httpx.TransportError:
        return
    if response.status_code == 200:
        answers.append(response)
