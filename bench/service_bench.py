"""Service benchmark: the HTTP API under a real uvicorn on loopback, against its targets.

Run from the repository root::

    .venv/bin/python bench/service_bench.py        # defaults below: about 20-40 s on 2 cores

What it does, in one process:

1. Starts ``python -m uvicorn api.main:app --fd N`` on a socket of 127.0.0.1 bound to a port the
   kernel chose (no free-port race), with
   ``ROADHEADER_DATABASE_PATH`` a temporary file and ``ROADHEADER_SOLVER_WORKERS=2`` (every other
   setting at its default, logs at INFO into a file of the temporary directory), and waits, bounded,
   for ``/livez`` and then for ``/readyz`` to report both workers warm.
2. Plans: the worked example and ``--plan-starts`` seeded random starts (``|d| <= 1 m``,
   ``|heading| <= 12 deg`` from the default centre line, ``s`` in [-5, 5] m, default limits).
   One untimed pass over HTTP and in-process warms both sides (the bench process builds its own
   solvers with ``planning.warm_up``). Then, with 1 client, ``--plan-rounds`` rounds in which each
   request is planned in-process (``planner.planning.search.plan``) and then
   over HTTP, interleaved, so machine load drifts hit both alike; the HTTP overhead is the ratio
   of the two p50s. Then the same requests from 8 concurrent clients (``--plan-rounds-8`` rounds
   each).
3. Measurements: tracking sessions of the worked example (``limits.max_steps`` 20, as in the
   tracking scenarios), every session created before the clock starts. Each client drives its own
   sessions with a seeded ``planner.sim.plant.Plant`` (random slip, UWB noise): sequence 1 is the
   start pose, then every answer's wheel speeds drive the plant one step and its next measurement
   is sent, until the session closes (about 30 measurements), then the client's next session.
   ``--measurements-1`` measurements with 1 client, ``--measurements-8`` per client with 8.
4. Every response that is not the expected 2xx (or a transport error) is an error; the target is
   zero. The server is stopped at the end, always (SIGINT, then SIGKILL of its process group).

Latency is client-side wall time of one request (httpx, one keep-alive connection per client
thread). Server-side means come from the service's own ``/metrics`` (request duration by route,
solver-job duration by kind), read before and after each phase. Client and server share the
machine's cores: the CPU time of the bench process and of the server's processes per phase is
printed so that can be judged.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from api.schemas import PlanRequestModel, plan_out, plan_request_to_planner  # noqa: E402
from bench._common import code_state, pct  # noqa: E402
from planner.model.problem import PlanRequest  # noqa: E402
from planner.model.roadway import Roadway  # noqa: E402
from planner.model.vehicle import Vehicle  # noqa: E402
from planner.planning import search as planning  # noqa: E402
from planner.sim.plant import NoiseModel, Plant  # noqa: E402
from tests.servers import listening_socket  # noqa: E402

WORKED_START = {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}
SESSION_PLAN_REQUEST: dict[str, Any] = {"start": WORKED_START, "limits": {"max_steps": 20}}
STEP_DURATION_S = 300.0  # the default limits.step_duration_s: wheel speeds [rad/s] -> [rad/step]
HTTP_TIMEOUT_S = 30.0
LIVEZ_TIMEOUT_S = 30.0
READY_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 20.0

TARGET_MEASUREMENT_P50_MS = 5.0
TARGET_PLAN_OVERHEAD = 1.3
TARGET_MEASUREMENTS_PER_S = 200.0


# --- small helpers -----------------------------------------------------------------------------


def table(headers: list[str], rows: list[list[object]], title: str | None = None) -> str:
    """A plain-text table; floats with 3 significant digits (at least one decimal)."""

    def cell(x: object) -> str:
        if isinstance(x, float):
            if not math.isfinite(x):
                return "-"
            return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"
        return str(x)

    cells = [[cell(x) for x in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]

    def line(r: list[str]) -> str:
        parts = [r[0].ljust(widths[0])] + [
            c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)
        ]
        return "  ".join(parts).rstrip()

    out = [title] if title else []
    out += [line(headers), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in cells]
    return "\n".join(out)


def cpu_model() -> str:
    with contextlib.suppress(OSError):
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def group_cpu_s(pgid: int, leader: int) -> tuple[float, float]:
    """CPU time [s] (user + system) of the server process and of the rest of its process group
    (fork server and solver workers), read from /proc; (nan, nan) where /proc is missing."""
    server = others = 0.0
    try:
        entries = os.listdir("/proc")
    except OSError:
        return math.nan, math.nan
    for name in entries:
        if not name.isdigit():
            continue
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[2]) != pgid:  # field 5 of stat: the process group
            continue
        cpu = (int(fields[11]) + int(fields[12])) / _TICKS  # utime, stime
        if int(name) == leader:
            server += cpu
        else:
            others += cpu
    return server, others


# --- the server --------------------------------------------------------------------------------


class Server:
    """``python -m uvicorn api.main:app`` in its own process group, on a loopback socket."""

    def __init__(
        self, directory: Path, extra_env: dict[str, str] | None = None, root: Path = ROOT
    ) -> None:
        self.log_path = directory / "server.log"
        env = dict(os.environ)
        env.update(
            {
                "ROADHEADER_DATABASE_PATH": str(directory / "roadheader.sqlite3"),
                "ROADHEADER_SOLVER_WORKERS": "2",
                **(extra_env or {}),
            }
        )
        self._log = self.log_path.open("wb")
        with listening_socket() as sock:  # the server keeps its own copy of the socket
            self.port = int(sock.getsockname()[1])
            self.base_url = f"http://127.0.0.1:{self.port}"
            fd = sock.fileno()
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "api.main:app", "--fd", str(fd)],
                cwd=root,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                pass_fds=(fd,),
                start_new_session=True,  # its own process group: workers included, stopped together
            )
        self.pgid = self.proc.pid

    def wait_ready(self) -> float:
        """Wait for /livez, then for /readyz with every worker warm; returns the seconds taken."""
        t0 = time.perf_counter()
        with httpx.Client(base_url=self.base_url, timeout=2.0) as client:
            self._poll(client, "/livez", LIVEZ_TIMEOUT_S, lambda b: b.get("status") == "alive")
            self._poll(
                client,
                "/readyz",
                READY_TIMEOUT_S,
                lambda b: (
                    b.get("status") == "ready"
                    and all(
                        p["workers_ready"] == p["workers_total"]
                        for p in b.get("pools", {"solver": b}).values()  # older: one pool
                    )
                ),
            )
        return time.perf_counter() - t0

    def _poll(
        self, client: httpx.Client, path: str, timeout_s: float, ok: Callable[[Any], bool]
    ) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited with {self.proc.returncode}")
            with contextlib.suppress(httpx.HTTPError, ValueError):
                if ok(client.get(path).json()):
                    return
            if time.monotonic() > deadline:
                raise TimeoutError(f"{path} did not answer as expected within {timeout_s:g} s")
            time.sleep(0.05)

    def cpu(self) -> tuple[float, float]:
        return group_cpu_s(self.pgid, self.proc.pid)

    def log_tail(self, lines: int = 30) -> str:
        with contextlib.suppress(OSError):
            tail = self.log_path.read_text(errors="replace").splitlines()[-lines:]
            return "\n".join(ln if len(ln) <= 400 else ln[:400] + " ..." for ln in tail)
        return ""

    def stop(self) -> str:
        """SIGINT (uvicorn's graceful stop), bounded; then SIGKILL to whatever is left of the
        group. Returns how it ended."""
        how = "exited by itself"
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
                how = f"stopped by SIGINT (exit {self.proc.returncode})"
            except subprocess.TimeoutExpired:
                how = "SIGINT not enough: killed"
        # the fork server and workers leave on their own once the server is gone; make sure
        deadline = time.monotonic() + 3.0
        while self._group_alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        if self._group_alive():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pgid, signal.SIGKILL)
            how += "; SIGKILL to the remaining process group"
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5.0)
        self._log.close()
        return how

    def _group_alive(self) -> bool:
        try:
            os.killpg(self.pgid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


# --- /metrics ----------------------------------------------------------------------------------

_SAMPLE = re.compile(r"^(\w+)\{(.*)\}\s+(\S+)$")  # label values may hold braces: {session_id}


def scrape(base_url: str) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
    """The service's Prometheus samples: {(name, labels): value}."""
    text = httpx.get(base_url + "/metrics", timeout=HTTP_TIMEOUT_S).text
    out = {}
    for ln in text.splitlines():
        m = _SAMPLE.match(ln)
        if m:
            labels = frozenset(re.findall(r'(\w+)="([^"]*)"', m.group(2)))
            out[(m.group(1), labels)] = float(m.group(3))
    return out


def mean_ms(before: dict[Any, float], after: dict[Any, float], name: str, **labels: str) -> float:
    """Mean of a histogram over the samples observed between two scrapes [ms]."""
    want = set(labels.items())

    def total(samples: dict[Any, float], suffix: str) -> float:
        return sum(v for (n, ls), v in samples.items() if n == name + suffix and want <= set(ls))

    count = total(after, "_count") - total(before, "_count")
    return (total(after, "_sum") - total(before, "_sum")) / count * 1e3 if count else math.nan


# --- load --------------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What one client saw in one phase."""

    latencies_s: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    replans: int = 0
    replan_latencies_s: list[float] = field(default_factory=list)


@dataclass
class Phase:
    name: str
    clients: int
    outcomes: list[Outcome]
    wall_s: float
    client_cpu_s: float
    server_cpu_s: float
    worker_cpu_s: float
    server_ms: float
    job_ms: float
    interleaved: bool = False
    """The client also ran the in-process planner between its requests."""

    @property
    def latencies_ms(self) -> list[float]:
        return [x * 1e3 for o in self.outcomes for x in o.latencies_s]

    @property
    def errors(self) -> list[str]:
        return [e for o in self.outcomes for e in o.errors]

    @property
    def ok(self) -> int:
        return len(self.latencies_ms)

    @property
    def per_s(self) -> float:
        """Requests per second over the phase (interleaved: over the time spent in requests)."""
        busy = sum(self.latencies_ms) / 1e3 if self.interleaved else self.wall_s
        return self.ok / busy if busy > 0 else math.nan


STOP = threading.Event()
"""Set when the bench is ending early: client threads stop before their next request."""


class Stopped(Exception):
    """Raised in a client thread when ``STOP`` is set."""


def post(client: httpx.Client, path: str, body: Any, expect: int, out: Outcome) -> Any | None:
    """POST and time it; a transport error or another status than ``expect`` is an error."""
    if STOP.is_set():
        raise Stopped
    t0 = time.perf_counter()
    try:
        r = client.post(path, json=body)
    except httpx.HTTPError as exc:
        out.errors.append(f"POST {path}: {type(exc).__name__}: {exc}")
        return None
    dt = time.perf_counter() - t0
    if r.status_code != expect:
        out.errors.append(f"POST {path}: {r.status_code} {r.text[:300]}")
        return None
    out.latencies_s.append(dt)
    return r.json()


def run_clients(
    server: Server,
    name: str,
    jobs: list[Callable[[httpx.Client, Outcome], None]],
    route: str,
    job_kind: str,
) -> Phase:
    """Run every job in its own thread (one client each), started together; the phase's stats."""
    barrier = threading.Barrier(len(jobs) + 1)

    def client_thread(job: Callable[[httpx.Client, Outcome], None]) -> Outcome:
        out = Outcome()
        try:
            with httpx.Client(base_url=server.base_url, timeout=HTTP_TIMEOUT_S) as client:
                client.get("/livez")  # open the keep-alive connection before the clock starts
                barrier.wait(READY_TIMEOUT_S)
                job(client, out)
        except (Stopped, threading.BrokenBarrierError):
            out.errors.append("client: stopped early")
        except Exception as exc:  # a bench bug still counts, and must not hang the others
            out.errors.append(f"client: {type(exc).__name__}: {exc}")
        return out

    before = scrape(server.base_url)
    srv0, wrk0 = server.cpu()
    pool = ThreadPoolExecutor(max_workers=len(jobs))
    try:
        futures = [pool.submit(client_thread, job) for job in jobs]
        barrier.wait(READY_TIMEOUT_S)
        t0, c0 = time.perf_counter(), time.process_time()
        outcomes = [f.result() for f in futures]
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    except BaseException:
        # Ctrl-C, SIGTERM or a failure here: release the clients (they stop before their next
        # request) and do not wait for them, so the caller can stop the server at once
        STOP.set()
        barrier.abort()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    srv1, wrk1 = server.cpu()
    after = scrape(server.base_url)
    return Phase(
        name,
        len(jobs),
        outcomes,
        wall,
        cpu,
        srv1 - srv0,
        wrk1 - wrk0,
        mean_ms(before, after, "roadheader_http_request_duration_seconds", route=route),
        mean_ms(before, after, "roadheader_solver_job_duration_seconds", kind=job_kind),
    )


def plan_bodies(starts: int, seed: int) -> list[dict[str, Any]]:
    """The worked example, then ``starts`` seeded random starts near the default centre line."""
    rng = np.random.default_rng(seed)
    roadway = Roadway()
    bodies: list[dict[str, Any]] = [{"start": dict(WORKED_START)}]
    for _ in range(starts):
        s, d = rng.uniform(-5.0, 5.0), rng.uniform(-1.0, 1.0)
        h = math.radians(rng.uniform(-12.0, 12.0))
        x, y, th = roadway.pose_to_mine([s, d, h])
        bodies.append(
            {"start": {"x_m": float(x), "y_m": float(y), "heading_deg": math.degrees(float(th))}}
        )
    return bodies


def drive_sessions(
    session_ids: list[str], quota: int, seed: int
) -> Callable[[httpx.Client, Outcome], None]:
    """A client that drives its sessions one after the other with a seeded plant, ``quota``
    measurements in all."""

    def job(client: httpx.Client, out: Outcome) -> None:
        sent = 0
        start = (
            WORKED_START["x_m"],
            WORKED_START["y_m"],
            math.radians(WORKED_START["heading_deg"]),
        )
        for i, sid in enumerate(session_ids):
            plant = Plant(start, Vehicle(), NoiseModel(), seed * 1000 + i)
            sequence = 1
            while sent < quota:
                z = plant.measure()
                body = {
                    "sequence": sequence,
                    "pose": {
                        "x_m": float(z[0]),
                        "y_m": float(z[1]),
                        "heading_deg": math.degrees(float(z[2])),
                    },
                }
                answer = post(client, f"/v1/sessions/{sid}/measurements", body, 200, out)
                sent += 1
                if answer is None:
                    break  # the error is counted; go on with the next session
                if answer["replanned"]:  # this measurement planned again in the worker
                    out.replans += 1
                    out.replan_latencies_s.append(out.latencies_s[-1])
                if answer["status"] != "executing":
                    break
                ws = answer["command"]["wheel_speeds"]
                plant.step(ws["left_rad_s"] * STEP_DURATION_S, ws["right_rad_s"] * STEP_DURATION_S)
                sequence += 1
            if sent >= quota:
                return
        out.errors.append(f"client ran out of sessions after {sent} of {quota} measurements")

    return job


def create_sessions(server: Server, count: int, out: Outcome) -> list[str]:
    """``count`` sessions of the worked example, two requests at a time (one per worker)."""

    def one(_: int) -> str | None:
        with httpx.Client(base_url=server.base_url, timeout=HTTP_TIMEOUT_S) as client:
            answer = post(client, "/v1/sessions", {"plan_request": SESSION_PLAN_REQUEST}, 201, out)
        return None if answer is None else str(answer["session_id"])

    with ThreadPoolExecutor(max_workers=2) as pool:
        ids = list(pool.map(one, range(count)))
    return [i for i in ids if i is not None]


# --- mixed load: measurements while the solver lane is full ----------------------------------

MAX_SIMULATION: dict[str, Any] = {
    "plan_request": SESSION_PLAN_REQUEST,
    "filter": {"kind": "svd-ukf"},
    "start_offset": {"lateral_m": 1.3, "heading_deg": 30.0},  # the corridor's edge, 30 deg off
    "max_steps": 200,
}
"""The largest simulation the service takes (about 10 s of one core, quiet)."""
TARGET_MIXED_P99_MS = 50.0


@dataclass
class MixedRun:
    """One measurement client's view, with what the background load got meanwhile."""

    name: str
    measurements: Outcome
    wall_s: float
    load_avg: float
    background: dict[str, Outcome] = field(default_factory=dict)
    route_ms: float = math.nan
    """Server-side mean of the measurement route [ms] (from /metrics)."""
    job_ms: float = math.nan
    """Mean of the measurement job in the tracking worker, submit to result [ms]."""


def _status_counts(out: Outcome) -> str:
    codes: dict[str, int] = {}
    for e in out.errors:
        m = re.search(r": (\d{3}) ", e)
        key = m.group(1) if m else "transport"
        codes[key] = codes.get(key, 0) + 1
    return ", ".join(f"{k}: {v}" for k, v in sorted(codes.items())) or "-"


def mixed_load(
    server: Server, session_ids: list[str], quota: int, bodies: list[dict[str, Any]], seed: int
) -> list[MixedRun]:
    """Measurements alone (baseline), then the same with two maximum-size simulations and eight
    plans in flight all along (each background client sends its next request as soon as the
    previous one is answered)."""
    runs = []
    half = len(session_ids) // 2
    for name, ids, loaded in (
        ("measurements alone (baseline)", session_ids[:half], False),
        ("with 2 max simulations + 8 plans in flight", session_ids[half:], True),
    ):
        done = threading.Event()
        background: dict[str, Outcome] = {"simulation": Outcome(), "plan": Outcome()}

        def hammer(path: str, body: Any, out: Outcome, done: threading.Event = done) -> None:
            with httpx.Client(base_url=server.base_url, timeout=600.0) as client:
                while not done.is_set() and not STOP.is_set():
                    post(client, path, body, 200, out)

        threads = []
        if loaded:
            jobs = [("/v1/simulations", MAX_SIMULATION, background["simulation"])] * 2
            jobs += [("/v1/plans", bodies[i % len(bodies)], background["plan"]) for i in range(8)]
            threads = [threading.Thread(target=hammer, args=job, daemon=True) for job in jobs]
            for t in threads:
                t.start()
            time.sleep(2.0)  # both simulations admitted, one running; the plans queueing
        out = Outcome()
        before = scrape(server.base_url)
        t0 = time.perf_counter()
        with httpx.Client(base_url=server.base_url, timeout=HTTP_TIMEOUT_S) as client:
            drive_sessions(ids, quota, seed)(client, out)
        wall = time.perf_counter() - t0
        load = os.getloadavg()[0]
        after = scrape(server.base_url)
        route = "/v1/sessions/{session_id}/measurements"
        means = (
            mean_ms(before, after, "roadheader_http_request_duration_seconds", route=route),
            mean_ms(before, after, "roadheader_solver_job_duration_seconds", kind="measurement"),
        )
        done.set()
        # what the background got while the measurements ran (a simulation still in flight
        # is left to end with the server; its thread is a daemon)
        seen = {k: Outcome(list(v.latencies_s), list(v.errors)) for k, v in background.items()}
        runs.append(MixedRun(name, out, wall, load, seen if loaded else {}, *means))
    return runs


def report_mixed(runs: list[MixedRun]) -> tuple[str, bool]:
    rows = []
    for r in runs:
        lat = [x * 1e3 for x in r.measurements.latencies_s]
        bg = r.background
        rows.append(
            [
                r.name,
                f"{r.wall_s:.1f}",
                len(lat),
                len(r.measurements.errors),
                pct(lat, 50),
                pct(lat, 95),
                pct(lat, 99),
                max(lat) if lat else math.nan,
                r.route_ms,
                r.job_ms,
                f"{len(bg['plan'].latencies_s)}/{_status_counts(bg['plan'])}" if bg else "-",
                pct([x * 1e3 for x in bg["plan"].latencies_s], 50) if bg else "-",
                f"{len(bg['simulation'].latencies_s)}/{_status_counts(bg['simulation'])}"
                if bg
                else "-",
                f"{r.load_avg:.2f}",
            ]
        )
    text = table(
        [
            "run",
            "wall [s]",
            "ok",
            "non-200",
            "p50 [ms]",
            "p95 [ms]",
            "p99 [ms]",
            "max [ms]",
            "route mean [ms]",
            "job mean [ms]",
            "plans ok/non-200",
            "plan p50 [ms]",
            "sims ok/non-200",
            "load avg",
        ],
        rows,
        title="Mixed load: measurement latency (client side) while the solver lane is full",
    )
    text += (
        "\nroute mean / job mean: the measurement route on the server, and its job in the tracking "
        "worker (submit to result), means over the run from /metrics"
    )
    loaded = runs[-1]
    p99 = pct([x * 1e3 for x in loaded.measurements.latencies_s], 99)
    ok = not loaded.measurements.errors and p99 <= TARGET_MIXED_P99_MS
    text += (
        f"\ntarget under load: no non-200 measurement and p99 <= {TARGET_MIXED_P99_MS:g} ms: "
        f"{'PASS' if ok else 'MISS'} (p99 {p99:.1f} ms, "
        f"{len(loaded.measurements.errors)} non-200: {_status_counts(loaded.measurements)})"
    )
    return text, ok


def run_mixed(
    server: Server, args: argparse.Namespace, bodies: list[dict[str, Any]], setup: Outcome
) -> list[MixedRun]:
    """Sessions for the mixed-load runs (created untimed), one untimed session to warm the
    tracking lane, then ``mixed_load``."""
    per_run = math.ceil(args.mixed_measurements / 25) + 1
    ids = create_sessions(server, 1 + 2 * per_run, setup)
    if len(ids) < 1 + 2 * per_run:
        raise RuntimeError("could not create the sessions: " + "; ".join(setup.errors[:3]))
    warm = Outcome()
    with httpx.Client(base_url=server.base_url, timeout=HTTP_TIMEOUT_S) as client:
        drive_sessions(ids[:1], 40, 990)(client, warm)
    setup.errors += [e for e in warm.errors if "ran out of sessions" not in e]
    return mixed_load(server, ids[1:], args.mixed_measurements, bodies, args.seed + 100)


def main_mixed(args: argparse.Namespace, extra_env: dict[str, str]) -> int:
    """``--only-mixed``: the mixed-load runs alone, on a server of their own."""
    load_start = os.getloadavg()
    print("Service benchmark, mixed load only (bench/service_bench.py --only-mixed)")
    print(
        f"machine: nproc={os.cpu_count()} ({cpu_model()})  python {platform.python_version()}  "
        f"load avg at start {load_start[0]:.2f}"
    )
    served = "this repository" if args.server_root == ROOT else str(args.server_root)
    print(f"code: {code_state('planner', 'api')}; server code: {served}")
    print(
        "server: python -m uvicorn api.main:app, ROADHEADER_SOLVER_WORKERS=2, "
        f"{' '.join(f'{k}={v}' for k, v in extra_env.items()) or 'other settings default'}; "
        f"--mixed-measurements {args.mixed_measurements}"
    )
    setup = Outcome()
    with tempfile.TemporaryDirectory(prefix="service-bench-") as tmp, sigterm_as_exit():
        server = Server(Path(tmp), extra_env, args.server_root)
        try:
            print(f"server ready {server.wait_ready():.1f} s after start")
            runs = run_mixed(server, args, plan_bodies(args.plan_starts, args.seed), setup)
        except BaseException:
            print(server.log_tail(), file=sys.stderr)
            raise
        finally:
            how = server.stop()
    text, ok = report_mixed(runs)
    print()
    print(text)
    for e in setup.errors[:5]:
        print(f"  setup error: {e}")
    print(f"server {how}; load avg at end {os.getloadavg()[0]:.2f}")
    return 0 if ok and not setup.errors else 1


# --- main --------------------------------------------------------------------------------------


@contextlib.contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """SIGTERM to the bench ends it through ``finally`` blocks (the server is stopped)."""

    def handler(signum: int, _: Any) -> None:
        STOP.set()
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plan-starts", type=int, default=9, help="random plan starts (default 9)")
    ap.add_argument(
        "--plan-rounds", type=int, default=6, help="1-client rounds over the plans (default 6)"
    )
    ap.add_argument(
        "--plan-rounds-8", type=int, default=2, help="rounds per client with 8 clients (default 2)"
    )
    ap.add_argument(
        "--measurements-1", type=int, default=300, help="measurements with 1 client (default 300)"
    )
    ap.add_argument(
        "--measurements-8",
        type=int,
        default=100,
        help="measurements per client with 8 clients (default 100)",
    )
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ap.add_argument(
        "--mixed-measurements",
        type=int,
        default=1500,
        help="measurements per mixed-load run, baseline and loaded (default 1500)",
    )
    ap.add_argument(
        "--server-root",
        type=Path,
        default=ROOT,
        help="serve the code of another checkout (e.g. an export of the code before a change; "
        "with --only-mixed); default this repository",
    )
    ap.add_argument("--only-mixed", action="store_true", help="run the mixed-load runs only")
    ap.add_argument(
        "--solver-nice",
        type=int,
        default=None,
        help="ROADHEADER_SOLVER_NICE of the server (default: the service's default)",
    )
    args = ap.parse_args()
    extra_env = {}
    if args.solver_nice is not None:
        extra_env["ROADHEADER_SOLVER_NICE"] = str(args.solver_nice)
    if args.only_mixed:
        return main_mixed(args, extra_env)
    for name in ("plan_starts", "plan_rounds", "plan_rounds_8", "measurements_1", "measurements_8"):
        if getattr(args, name) < (0 if name == "plan_starts" else 1):
            ap.error(f"--{name.replace('_', '-')} is too small")

    t_total = time.perf_counter()
    load_start = os.getloadavg()
    import fastapi
    import uvicorn

    print("Service benchmark (bench/service_bench.py)")
    print(
        f"machine: nproc={os.cpu_count()} ({cpu_model()})  python {platform.python_version()}  "
        f"uvicorn {uvicorn.__version__}  fastapi {fastapi.__version__}  httpx {httpx.__version__}"
        f"  load avg at start {load_start[0]:.2f}"
    )
    print(f"code: {code_state('planner', 'api')}")
    print(
        f"args: --plan-starts {args.plan_starts} --plan-rounds {args.plan_rounds} "
        f"--plan-rounds-8 {args.plan_rounds_8} --measurements-1 {args.measurements_1} "
        f"--measurements-8 {args.measurements_8} --seed {args.seed}"
    )
    print(
        "server: python -m uvicorn api.main:app on 127.0.0.1, ROADHEADER_SOLVER_WORKERS=2, "
        "SQLite in a temporary directory, other settings default; client and server share the cores"
    )
    print()

    bodies = plan_bodies(args.plan_starts, args.seed)
    requests: list[PlanRequest] = [
        plan_request_to_planner(PlanRequestModel.model_validate(b)) for b in bodies
    ]
    setup_errors = Outcome()
    phases: list[Phase] = []
    inproc_ms: list[float] = []
    wire_ms: list[float] = []
    http_solver_ms: list[float] = []
    inproc_solver_ms: list[float] = []
    http_ms_interleaved: list[float] = []
    stop_how = "not started"

    with tempfile.TemporaryDirectory(prefix="service-bench-") as tmp, sigterm_as_exit():
        server = Server(Path(tmp), extra_env)
        try:
            ready_s = server.wait_ready()
            print(
                f"server ready (both workers warm) {ready_s:.1f} s after start, port {server.port}"
            )

            # warm both sides: the bench's own solvers, and every request once on each worker
            t0 = time.perf_counter()
            planning.warm_up(15)
            for r in requests:
                planning.plan(r)
            with httpx.Client(base_url=server.base_url, timeout=HTTP_TIMEOUT_S) as client:
                for b in bodies + bodies:  # sequential requests alternate between the 2 workers
                    post(client, "/v1/plans", b, 200, setup_errors)
            print(
                "warm-up (in-process solver build, one pass each side) "
                f"{time.perf_counter() - t0:.1f} s"
            )

            # 1 client, interleaved with the in-process planner
            def one_client_plans(client: httpx.Client, out: Outcome) -> None:
                for _ in range(args.plan_rounds):
                    for b, r in zip(bodies, requests, strict=True):
                        t0 = time.perf_counter()
                        p = planning.plan(r)
                        t1 = time.perf_counter()
                        plan_out(p, "plan-bench").model_dump_json()  # what the worker adds
                        inproc_ms.append((t1 - t0) * 1e3)
                        wire_ms.append((time.perf_counter() - t1) * 1e3)
                        answer = post(client, "/v1/plans", b, 200, out)
                        if answer is not None:
                            http_ms_interleaved.append(out.latencies_s[-1] * 1e3)
                            # plan()'s own clock, in the worker and here (SolverInfo)
                            http_solver_ms.append(answer["solver"]["solve_time_ms"])
                            inproc_solver_ms.append(p.solver.solve_time_ms)

            plan1 = run_clients(server, "plan", [one_client_plans], "/v1/plans", "plan")
            plan1.interleaved = True
            phases.append(plan1)

            def plans_from(offset: int) -> Callable[[httpx.Client, Outcome], None]:
                def job(client: httpx.Client, out: Outcome) -> None:
                    order = bodies[offset:] + bodies[:offset]
                    for _ in range(args.plan_rounds_8):
                        for b in order:
                            post(client, "/v1/plans", b, 200, out)

                return job

            phases.append(
                run_clients(
                    server,
                    "plan",
                    [plans_from(i % len(bodies)) for i in range(8)],
                    "/v1/plans",
                    "plan",
                )
            )

            # sessions: created before the clock starts (about 30 measurements each)
            per_session = 25  # fewer than a session takes: a spare per client in any case
            n1 = math.ceil(args.measurements_1 / per_session) + 1
            n8 = math.ceil(args.measurements_8 / per_session) + 1
            t0 = time.perf_counter()
            ids = create_sessions(server, 2 + n1 + 8 * n8, setup_errors)
            t_sessions = time.perf_counter() - t0
            print(f"{len(ids)} sessions created in {t_sessions:.1f} s (untimed)")
            if len(ids) < 2 + n1 + 8 * n8:
                raise RuntimeError(
                    "could not create the sessions: " + "; ".join(setup_errors.errors[:3])
                )
            warm, ids = ids[:2], ids[2:]
            # one untimed session per worker first (the tracker's code paths, replans)
            warm_phase = run_clients(
                server,
                "warm",
                [drive_sessions([warm[i]], 40, 900 + i) for i in range(2)],
                "/v1/sessions/{session_id}/measurements",
                "measurement",
            )
            setup_errors.errors += [e for e in warm_phase.errors if "ran out of sessions" not in e]
            phases.append(
                run_clients(
                    server,
                    "measurement",
                    [drive_sessions(ids[:n1], args.measurements_1, args.seed)],
                    "/v1/sessions/{session_id}/measurements",
                    "measurement",
                )
            )
            ids = ids[n1:]
            phases.append(
                run_clients(
                    server,
                    "measurement",
                    [
                        drive_sessions(
                            ids[i * n8 : (i + 1) * n8], args.measurements_8, args.seed + 1 + i
                        )
                        for i in range(8)
                    ],
                    "/v1/sessions/{session_id}/measurements",
                    "measurement",
                )
            )
            mixed = run_mixed(server, args, bodies, setup_errors)
        except BaseException:
            print("\nthe bench failed; last lines of the server log:", file=sys.stderr)
            print(server.log_tail(), file=sys.stderr)
            raise
        finally:
            stop_how = server.stop()

    # --- report ---------------------------------------------------------------------------------
    rows = []
    for ph in phases:
        lat = ph.latencies_ms
        replans = sum(o.replans for o in ph.outcomes)
        rows.append(
            [
                f"{ph.name}, {ph.clients} client{'s' if ph.clients > 1 else ''}"
                + (" (*)" if ph.interleaved else ""),
                ph.ok,
                len(ph.errors),
                pct(lat, 50),
                pct(lat, 95),
                max(lat) if lat else math.nan,
                ph.per_s,
                ph.server_ms,
                ph.job_ms,
                f"{ph.client_cpu_s:.1f}/{ph.server_cpu_s:.1f}/{ph.worker_cpu_s:.1f}/{ph.wall_s:.1f}",
                replans if ph.name == "measurement" else "-",
            ]
        )
    print()
    print(
        table(
            [
                "phase",
                "ok",
                "errors",
                "p50 [ms]",
                "p95 [ms]",
                "max [ms]",
                "req/s",
                "server mean [ms]",
                "worker job mean [ms]",
                "CPU client/server/workers/wall [s]",
                "replans",
            ],
            rows,
            title="Latency per request (client side), throughput, server-side means from /metrics",
        )
    )
    print(
        "server mean: roadheader_http_request_duration_seconds of the route; worker job mean: "
        "roadheader_solver_job_duration_seconds of the job kind, submit to result with the IPC "
        "(both means over the phase)"
    )
    print(
        "(*) interleaved with the in-process planner: req/s over the time spent in requests, "
        "client CPU includes the in-process plans"
    )

    _, plan8, meas1, meas8 = phases
    in50, in95 = pct(inproc_ms, 50), pct(inproc_ms, 95)
    http50 = pct(http_ms_interleaved, 50)
    ratio = http50 / in50 if in50 > 0 else math.nan
    pair = [h / i for h, i in zip(http_ms_interleaved, inproc_ms, strict=False) if i > 0]
    print()
    print(
        f"in-process planning.plan() on the same {len(requests)} requests, interleaved with the "
        f"1-client HTTP plans ({len(inproc_ms)} each): p50 {in50:.1f} ms, p95 {in95:.1f} ms; "
        f"HTTP p50 {http50:.1f} ms; HTTP - in-process p50 {http50 - in50:+.1f} ms; "
        f"median of the per-request ratios {statistics.median(pair) if pair else math.nan:.2f}"
    )
    print(
        f"of the overhead: the wire form of the plan (plan_out + model_dump_json, which the "
        f"worker runs after plan()) p50 {pct(wire_ms, 50):.1f} ms in-process; worker job "
        f"(submit to result) {plan1.job_ms:.1f} ms and server route {plan1.server_ms:.1f} ms mean "
        f"(in-process mean {statistics.fmean(inproc_ms) if inproc_ms else math.nan:.1f} ms)"
    )
    print(
        "plan()'s own clock (solver.solve_time_ms of the plan) p50: in the worker "
        f"{pct(http_solver_ms, 50):.1f} ms, in-process {pct(inproc_solver_ms, 50):.1f} ms"
    )

    for ph in (meas1, meas8):
        rl = [x * 1e3 for o in ph.outcomes for x in o.replan_latencies_s]
        if rl:
            print(
                f"measurements with a replan, {ph.clients} client(s): {len(rl)} of {ph.ok}, "
                f"latency {min(rl):.0f}..{max(rl):.0f} ms (included in the rows above)"
            )

    mixed_text, mixed_ok = report_mixed(mixed)
    print()
    print(mixed_text)

    errors = [*setup_errors.errors, *(e for ph in phases for e in ph.errors)]

    def verdict(ok: bool) -> str:
        return "PASS" if ok else "MISS"

    m50 = pct(meas1.latencies_ms, 50)
    summary = [
        ["measurement p50, 1 client [ms]", f"{m50:.2f}", f"<= {TARGET_MEASUREMENT_P50_MS:g}",
         verdict(m50 <= TARGET_MEASUREMENT_P50_MS)],
        ["measurement p95, 1 client [ms] (info)", f"{pct(meas1.latencies_ms, 95):.2f}", "-", "-"],
        ["measurement p50 / p95, 8 clients [ms] (info)",
         f"{pct(meas8.latencies_ms, 50):.2f} / {pct(meas8.latencies_ms, 95):.2f}", "-", "-"],
        ["measurements/s, 8 clients", f"{meas8.per_s:.0f}", f">= {TARGET_MEASUREMENTS_PER_S:g}",
         verdict(meas8.per_s >= TARGET_MEASUREMENTS_PER_S)],
        ["measurements/s, 1 client (info)", f"{meas1.per_s:.0f}", "-", "-"],
        ["HTTP overhead on a plan (HTTP p50 / in-process p50)", f"{ratio:.2f}x",
         f"<= {TARGET_PLAN_OVERHEAD:g}x", verdict(ratio <= TARGET_PLAN_OVERHEAD)],
        ["plan p50 / p95, 1 client [ms] (info)",
         f"{pct(plan1.latencies_ms, 50):.1f} / {pct(plan1.latencies_ms, 95):.1f}", "-", "-"],
        ["plan p50 / p95, 8 clients [ms] (info)",
         f"{pct(plan8.latencies_ms, 50):.1f} / {pct(plan8.latencies_ms, 95):.1f}", "-", "-"],
        ["plans/s, 8 clients (info)", f"{plan8.per_s:.1f}", "-", "-"],
        ["errors (all requests, setup included)", str(len(errors)), "0", verdict(not errors)],
        ["mixed load: measurement p99 [ms], none non-200",
         f"{pct([x * 1e3 for x in mixed[-1].measurements.latencies_s], 99):.1f}",
         f"<= {TARGET_MIXED_P99_MS:g}", verdict(mixed_ok)],
    ]  # fmt: skip
    print()
    print(table(["metric", "measured", "target", "verdict"], summary, title="Summary"))
    for e in errors[:10]:
        print(f"  error: {e}")
    load_end = os.getloadavg()
    print(
        f"server {stop_how}; total bench wall time {time.perf_counter() - t_total:.0f} s; "
        f"load avg at start {load_start[0]:.2f}, at end {load_end[0]:.2f} "
        "(the 2 cores are shared by the clients, the server and anything else running)"
    )
    return 0 if not errors and mixed_ok else 1


if __name__ == "__main__":
    sys.exit(main())
