"""Replica benchmark: session measurements/s with one and with two service replicas on one
PostgreSQL ledger, against one replica on SQLite (the default) in the same run.

Run from the repository root (needs PostgreSQL's binaries, Debian's ``postgresql`` package)::

    .venv/bin/python bench/replica_bench.py      # defaults below: about 2 minutes on 2 cores

What it does:

1. Starts a PostgreSQL server of its own (``tests/postgres.py``: ``initdb`` + ``pg_ctl`` in a
   temporary directory, on a free port of 127.0.0.1) with ``fsync`` on, as a production server
   runs, since the SQLite ledger fsyncs every commit too (``--pg-fsync-off`` for the tests'
   setting).
2. Starts every set-up's replicas (``python -m uvicorn api.main:app``, the server of
   ``bench/service_bench.py``), one set-up after the other, each replica with
   ``ROADHEADER_SOLVER_WORKERS=1``, ``ROADHEADER_TRACKING_WORKERS`` as the set-up says and
   ``ROADHEADER_WARM_STEPS=[20]``, on a temporary SQLite file or on a fresh schema of the
   PostgreSQL server, and waits until every worker is warm. Idle replicas take no CPU.
3. ``--rounds`` rounds; in each, every set-up in turn (interleaved, so that a drift of the
   machine's load hits all alike): tracking sessions of the worked example (``max_steps`` 20)
   are created on its first replica, untimed; then ``--clients`` client threads, started
   together, each drive their own sessions with a seeded ``planner.sim.plant.Plant``
   (``bench/service_bench.drive_sessions``) for ``--measurements`` measurements each. With two
   replicas every client sends each request to the next replica in turn, as a round-robin load
   balancer would, so consecutive measurements of a session are answered by different processes
   (each continues from the state the other committed).
4. Prints one row per set-up: the median over the rounds of measurements/s (the phase's
   measurements over its wall time) and the rounds' range, client-side latency percentiles over
   all rounds, errors (the target is zero), the CPU time per measurement of the service's
   processes and of the PostgreSQL server (from /proc; "per core-s" is its inverse, the
   measurements one core could answer in a second: the capacity, less sensitive to what else
   runs on the machine than the rate is) and the ratios of the medians to the baselines.

"PostgreSQL, 1 replica x 2 tracking workers" has as many tracking workers as the two replicas
together: the two-replica row is to be read against it (what a second process adds beyond its
worker) as well as against one replica with one worker. Clients, replicas and PostgreSQL share
the machine's cores; the load average before and after is printed so a busy machine shows.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._common import code_state, pct  # noqa: E402
from bench.service_bench import (  # noqa: E402
    _TICKS,
    HTTP_TIMEOUT_S,
    Outcome,
    Server,
    cpu_model,
    create_sessions,
    drive_sessions,
    sigterm_as_exit,
    table,
)
from tests.postgres import PostgresServer, postgres_server  # noqa: E402

MEASUREMENTS_PER_SESSION = 25  # a worked-example session closes after about 30


@dataclass(frozen=True)
class SetUp:
    name: str
    backend: str  # "sqlite" or "postgresql"
    replicas: int
    tracking_workers: int  # per replica


SETUPS = (
    SetUp("SQLite, 1 replica", "sqlite", 1, 1),
    SetUp("PostgreSQL, 1 replica", "postgresql", 1, 1),
    SetUp("PostgreSQL, 1 replica x 2 tracking workers", "postgresql", 1, 2),
    SetUp("PostgreSQL, 2 replicas", "postgresql", 2, 1),
)


@dataclass
class Result:
    """One set-up's phases, one per round."""

    setup: SetUp
    ready_s: float = math.nan
    rates: list[float] = field(default_factory=list)  # [measurements/s] per round
    latencies_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    measurements: int = 0
    service_cpu_s: float = 0.0  # the replicas' processes, workers included
    database_cpu_s: float = 0.0  # the PostgreSQL server's processes

    @property
    def cpu_ms(self) -> float:
        """CPU time of the service and its database per measurement [ms]."""
        return (self.service_cpu_s + self.database_cpu_s) / self.measurements * 1e3

    @property
    def per_s(self) -> float:
        """The median over the rounds [measurements/s]."""
        return statistics.median(self.rates) if self.rates else math.nan


class RoundRobin:
    """What a round-robin load balancer does: each POST goes to the next replica's connection."""

    def __init__(self, clients: list[httpx.Client]) -> None:
        self._clients = clients
        self._next = 0

    def post(self, path: str, json: Any) -> httpx.Response:
        client = self._clients[self._next % len(self._clients)]
        self._next += 1
        return client.post(path, json=json)


def start(setup: SetUp, pg: PostgresServer, directory: Path) -> list[Server]:
    """The set-up's replicas, started (not yet ready)."""
    env = {
        "ROADHEADER_SOLVER_WORKERS": "1",
        "ROADHEADER_TRACKING_WORKERS": str(setup.tracking_workers),
        "ROADHEADER_WARM_STEPS": "[20]",
        "ROADHEADER_LOG_LEVEL": "WARNING",
    }
    if setup.backend == "postgresql":
        env["ROADHEADER_DATABASE_URL"] = pg.fresh_ledger_url()
    servers = []
    for i in range(setup.replicas):
        replica = directory / f"replica-{i}"
        replica.mkdir(parents=True)
        servers.append(Server(replica, env))
    return servers


def database_cpu_s(pg: PostgresServer) -> float:
    """CPU time [s] (user + system) of the PostgreSQL server: the postmaster and its children
    (each backend is a process of its own, in a session of its own: found by parent pid)."""
    postmaster = int((pg.directory / "data" / "postmaster.pid").read_text().split()[0])
    total = 0.0
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(name) == postmaster or int(fields[1]) == postmaster:
            total += (int(fields[11]) + int(fields[12])) / _TICKS  # utime, stime
    return total


def cpu_s(servers: list[Server], pg: PostgresServer) -> tuple[float, float]:
    """CPU time [s] of the replicas (all their processes) and of the database."""
    return sum(sum(s.cpu()) for s in servers), database_cpu_s(pg)


def phase(
    servers: list[Server], pg: PostgresServer, result: Result, args: argparse.Namespace, seed: int
) -> None:
    """Create the sessions (untimed), then drive them from ``--clients`` threads at once."""
    per_client = math.ceil(args.measurements / MEASUREMENTS_PER_SESSION) + 1
    setup_out = Outcome()
    ids = create_sessions(servers[0], args.clients * per_client, setup_out)
    if setup_out.errors or len(ids) < args.clients * per_client:
        raise RuntimeError(f"creating the sessions failed: {setup_out.errors[:3]}")
    outcomes = [Outcome() for _ in range(args.clients)]
    barrier = threading.Barrier(args.clients + 1)

    def client(i: int) -> None:
        conns = [httpx.Client(base_url=s.base_url, timeout=HTTP_TIMEOUT_S) for s in servers]
        try:
            for c in conns:
                c.get("/livez")  # keep-alive connections open before the clock starts
            barrier.wait()
            mine = ids[i * per_client : (i + 1) * per_client]
            job = drive_sessions(mine, args.measurements, seed * 100 + i)
            job(RoundRobin(conns), outcomes[i])  # type: ignore[arg-type]
        finally:
            for c in conns:
                c.close()

    threads = [threading.Thread(target=client, args=(i,)) for i in range(args.clients)]
    for t in threads:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    service0, database0 = cpu_s(servers, pg)
    for t in threads:
        t.join()
    wall_s = time.perf_counter() - t0
    service1, database1 = cpu_s(servers, pg)
    result.service_cpu_s += service1 - service0
    result.database_cpu_s += database1 - database0
    latencies = [x * 1e3 for o in outcomes for x in o.latencies_s]
    result.rates.append(len(latencies) / wall_s)
    result.latencies_ms += latencies
    result.measurements += len(latencies)
    result.errors += [e for o in outcomes for e in o.errors]


def report(results: list[Result]) -> str:
    base_sqlite = results[0].per_s
    base_pg = next(r.per_s for r in results if r.setup.backend == "postgresql")
    rows: list[list[object]] = [
        [
            r.setup.name,
            r.setup.replicas * r.setup.tracking_workers,
            r.measurements,
            len(r.errors),
            r.per_s,
            f"{min(r.rates):.1f}-{max(r.rates):.1f}",
            pct(r.latencies_ms, 50),
            pct(r.latencies_ms, 95),
            r.cpu_ms,
            r.database_cpu_s / r.measurements * 1e3,
            1e3 / r.cpu_ms,
            r.per_s / base_sqlite,
            r.per_s / base_pg,
        ]
        for r in results
    ]
    return table(
        [
            "set-up",
            "tracking workers",
            "measurements",
            "errors",
            "measurements/s",
            "rounds' range",
            "p50 [ms]",
            "p95 [ms]",
            "CPU [ms]",
            "of it DB [ms]",
            "per core-s",
            "x SQLite 1",
            "x PostgreSQL 1",
        ],
        rows,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=4, help="client threads (default 4)")
    ap.add_argument(
        "--measurements", type=int, default=100, help="measurements per client (default 100)"
    )
    ap.add_argument("--rounds", type=int, default=3, help="rounds over the set-ups (default 3)")
    ap.add_argument("--seed", type=int, default=0, help="random seed of the plants (default 0)")
    ap.add_argument(
        "--pg-fsync-off", action="store_true", help="run PostgreSQL with fsync=off (as the tests)"
    )
    args = ap.parse_args()
    if min(args.clients, args.measurements, args.rounds) < 1:
        ap.error("--clients, --measurements and --rounds must be at least 1")
    load_start = os.getloadavg()[0]
    print("Replica benchmark (bench/replica_bench.py)")
    print(
        f"machine: nproc={os.cpu_count()} ({cpu_model()})  python {platform.python_version()}"
        f"  load avg at start {load_start:.2f}"
    )
    print(f"code: {code_state('planner', 'api')}")
    print(
        f"args: --clients {args.clients} --measurements {args.measurements}"
        f" --rounds {args.rounds} --seed {args.seed}"
        + (" --pg-fsync-off" if args.pg_fsync_off else "")
    )
    results = [Result(setup) for setup in SETUPS]
    with (
        sigterm_as_exit(),
        postgres_server(fsync=not args.pg_fsync_off) as pg,
        tempfile.TemporaryDirectory(prefix="replica-bench-") as tmp,
    ):
        version = pg.execute("SHOW server_version")[0][0]
        print(f"PostgreSQL {version} on 127.0.0.1:{pg.port}, fsync {not args.pg_fsync_off}")
        replicas: list[list[Server]] = []
        try:
            for result in results:  # one set-up at a time: a start warms its workers
                t0 = time.perf_counter()
                replicas.append(start(result.setup, pg, Path(tmp) / str(len(replicas))))
                for server in replicas[-1]:
                    server.wait_ready()
                result.ready_s = time.perf_counter() - t0
            print(f"every set-up ready ({sum(len(r) for r in replicas)} replicas)\n")
            for k in range(args.rounds):  # interleaved: a drift in the machine's load hits all
                for result, servers in zip(results, replicas, strict=True):
                    phase(servers, pg, result, args, seed=args.seed + k)
                    print(
                        f"round {k + 1}: {result.setup.name}: {result.rates[-1]:.1f}"
                        f" measurements/s ({len(result.errors)} errors so far)",
                        flush=True,
                    )
        finally:
            for servers in replicas:
                for server in servers:
                    server.stop()
    print()
    print(report(results))
    print(f"\nload avg at start {load_start:.2f}, at the end {os.getloadavg()[0]:.2f}")
    errors = [e for r in results for e in r.errors]
    for e in errors[:5]:
        print(f"error: {e}")
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
