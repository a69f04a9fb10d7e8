"""Worker lanes: CPU-heavy jobs run in warm processes, off the event loop, within a deadline.

Why processes: a plan is 50-500 ms of IPOPT and shapely holding the GIL; in a thread it would stall
every other request (``/livez`` included). The service runs two ``WorkerPool`` lanes: the solver
lane (plans, compares, session starts, simulations) and the tracking lane (session measurements),
so a measurement never queues behind a solve.

Each pool slot is a one-worker ``pebble.ProcessPool``. pebble gives per-task timeouts (the
overrunning worker is terminated and pebble starts a new one), runs our ``init_worker`` in every
worker it starts, before the worker takes a task, and reports a worker that dies under a task
(``ProcessExpired``). Slots are one-worker pools, not one pool of N, because jobs are handed to a
slot only once it is known to be free and warm (this module's idle queue): a job never waits in
pebble's queue, where it could not be withdrawn without killing the worker that picks it up, and
the admission, the queue wait and the bulk limit below stay ours to decide.

A slot is ready (and counted by ``/readyz``) once its worker has answered a probe job
(``worker_pid``); the probe runs after the initializer, so a new worker, and every replacement
after a timeout or a crash, is warm before it takes work. A watcher checks every ready worker
several times a second: a worker that died while idle (``kill -9``, the OOM killer) is noticed
within about a second and replaced, and the slot does not count as ready meanwhile. (pebble marks
a one-worker pool whose idle worker died as broken; such a pool is replaced as a whole.)

Solver builds never count against a job's deadline. Every worker builds the solvers of
``warm_steps`` in its initializer; a job for another step limit names it (``steps``), and a slot
that has not built that limit's solvers first runs ``warm_up`` for it as a job of its own, under
the start-up timeout, before the job itself starts on its deadline. The slot remembers what it
has built (a replacement starts again from ``warm_steps``).

Admission: at most ``queue_limit`` jobs are admitted at once (running plus waiting for a slot);
beyond that, and when no slot frees up within ``queue_wait_s``, ``WorkerOverloaded`` (503 with
Retry-After) sheds the load instead of piling it up. Bulk jobs (simulations, compare variants)
also hold one of ``bulk_limit`` places while they run, so they never take every slot of the
solver lane and a plan always finds a worker.

Jobs are module-level functions with plain picklable arguments and results (planner dataclasses
and JSON strings). Planner errors do not survive pickling (their ``__init__`` takes other arguments
than ``Exception.args``), so ``call`` returns them as a ``_Failed`` record that the event loop side
turns back into the planner error.

Workers come from the ``forkserver`` start method: the server process imports the planner once
(``set_forkserver_preload``) and forks each worker from that clean, single-threaded state, so a new
worker costs its warm-up only, and no worker is forked from the threaded server process. As with
any non-fork start method, a script that builds the app itself must guard its entry point with
``if __name__ == "__main__":`` (each worker re-imports the main module); uvicorn and pytest do.
Workers watch the service's pid and exit when it is gone (``kill -9`` included).
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import CancelledError, Future
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from contextlib import asynccontextmanager, suppress
from dataclasses import dataclass
from typing import Any, TypeVar

from pebble import ProcessExpired, ProcessPool

from api.schemas import plan_out, simulation_out
from planner.model.errors import (
    FilterDiverged,
    InvalidGeometry,
    InvalidParameter,
    PlanInfeasible,
    PlannerError,
    SolverFailed,
)
from planner.model.problem import PlanRequest
from planner.planning.search import plan_with, warm_up
from planner.sim.simulation import SimulationConfig, simulate

T = TypeVar("T")
log = logging.getLogger("api.workers")

_SERVER_POLL_S = 0.5  # [s] how often a worker checks that the service is still there
_WATCH_S = 0.25  # [s] how often the pool checks that its ready workers are alive
_GRACE_S = 5.0  # [s] past a job's deadline, how long pebble may take to end it before we do

PRELOAD = ["api.workers", "api.sessions"]
"""Modules the fork server imports once, so that workers start with them loaded."""


# --- errors ------------------------------------------------------------------------------------


class WorkerError(Exception):
    """Root of the pool's own errors (each becomes a 503 problem)."""


class WorkerOverloaded(WorkerError):
    """Too many jobs admitted, or no worker became free in time."""


class WorkerTimeout(WorkerError):
    """A job overran its wall-time budget; its worker was killed and is being replaced."""


class WorkerCrashed(WorkerError):
    """A worker process died under a job."""


class _NotStarted(Exception):
    """The worker chosen for a job was gone before the job started (safe to try another)."""


_ATTEMPTS = 2
"""Workers a job is offered to when the first one turns out to be dead before it starts."""


# --- the worker side ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Failed:
    """A planner error, in a form that pickles."""

    kind: str
    args: tuple[Any, ...]

    @staticmethod
    def of(exc: PlannerError) -> _Failed:
        if isinstance(exc, InvalidParameter | InvalidGeometry):
            return _Failed(type(exc).__name__, (exc.field, exc.message))
        if isinstance(exc, PlanInfeasible):
            return _Failed("PlanInfeasible", (exc.message, exc.blocking))
        if isinstance(exc, SolverFailed):
            return _Failed("SolverFailed", (exc.message, exc.status))
        if isinstance(exc, FilterDiverged):
            return _Failed("FilterDiverged", (str(exc),))
        return _Failed("PlannerError", (str(exc),))

    def rebuild(self) -> PlannerError:
        kinds: dict[str, Callable[..., PlannerError]] = {
            "InvalidParameter": InvalidParameter,
            "InvalidGeometry": InvalidGeometry,
            "PlanInfeasible": PlanInfeasible,
            "SolverFailed": SolverFailed,
            "FilterDiverged": FilterDiverged,
        }
        return kinds.get(self.kind, PlannerError)(*self.args)


def _die_with_server(server_pid: int) -> None:
    """End this worker soon after the service process is gone.

    After ``kill -9`` of the service nothing else stops an idle worker: it waits on its job
    queue, and it keeps the fork server alive too (every child holds the server's "alive" pipe).
    A daemon thread polls the service's pid; a busy worker goes when its job ends.
    """

    def watch() -> None:
        while True:
            try:
                os.kill(server_pid, 0)
            except ProcessLookupError:
                os._exit(0)
            except PermissionError:  # alive, under another user (not our case, but not gone)
                pass
            time.sleep(_SERVER_POLL_S)

    threading.Thread(target=watch, name="server-watch", daemon=True).start()


def init_worker(server_pid: int, warm_steps: tuple[int, ...], nice: int = 0) -> None:
    """Initializer of every worker: leave Ctrl-C to the server, end with it, lower its CPU
    priority by ``nice``, build the solvers of ``warm_steps``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # pebble ends an overrunning worker with SIGTERM; its own handler would wait for IPOPT to
    # return to Python, the default action ends the process at once
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_server(server_pid)
    if nice:
        os.nice(nice)
    for n in warm_steps:
        warm_up(n)


def worker_pid() -> int:
    """The probe job of every new worker: it runs after the warm-up, so its answer means warm."""
    return os.getpid()


def call(fn: Callable[..., T], *args: Any) -> T | _Failed:
    """Run a job in the worker; planner errors come back as ``_Failed``."""
    try:
        return fn(*args)
    except PlannerError as exc:
        return _Failed.of(exc)


def plan_job(request: PlanRequest, planner: str, plan_id: str) -> str:
    """Plan ``request`` with ``planner``; the PlanOut JSON."""
    return plan_out(plan_with(request, planner), plan_id).model_dump_json()


def simulate_job(config: SimulationConfig, plan_id: str) -> str:
    """One closed-loop run; the SimulationOut JSON."""
    return simulation_out(simulate(config), plan_id).model_dump_json()


# --- the event-loop side -----------------------------------------------------------------------

JobObserver = Callable[[str, float, str], None]
"""Called after every job with (kind, duration [s], outcome: ok|error|timeout|crashed)."""

ReplacementObserver = Callable[[str, str], None]
"""Called when a worker is replaced, with (pool name, reason: timeout|crashed|died|start)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class _Place:
    """A bulk job's place (of ``bulk_limit``), released once, by whoever sees the job end."""

    def __init__(self, semaphore: asyncio.Semaphore) -> None:
        self._semaphore = semaphore
        self._held = True
        self.handed_over = False
        """Set while a started job holds it: then the job's end releases it, not the caller."""

    def release(self) -> None:
        if self._held:
            self._held = False
            self._semaphore.release()


class _Slot:
    """One worker: a one-worker pebble pool, the worker's pid once warm, and its generation."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.pool: ProcessPool | None = None
        self.generation = 0
        self.ready = False
        self.pid: int | None = None
        self.failures = 0
        self.built: set[int] = set()
        """Step limits whose solvers this slot's current worker has built."""


class WorkerPool:
    """``workers`` warm worker processes behind an admission limit (one lane of the service)."""

    def __init__(
        self,
        workers: int,
        *,
        warm_steps: tuple[int, ...],
        queue_limit: int,
        queue_wait_s: float,
        start_timeout_s: float,
        name: str = "solver",
        nice: int = 0,
        bulk_limit: int | None = None,
        observer: JobObserver | None = None,
        on_replace: ReplacementObserver | None = None,
    ) -> None:
        self.name = name
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(PRELOAD)
        self._warm_steps = warm_steps
        self._nice = nice
        self.queue_limit = queue_limit
        self._queue_wait_s = queue_wait_s
        self._start_timeout_s = start_timeout_s
        self._observer = observer
        self._on_replace = on_replace
        self._slots = [_Slot(i) for i in range(workers)]
        self._idle: asyncio.Queue[tuple[_Slot, int]] = asyncio.Queue()
        self.bulk_limit = bulk_limit
        self._bulk = None if bulk_limit is None else asyncio.Semaphore(bulk_limit)
        self._tasks: set[asyncio.Task[None]] = set()
        self.admitted = 0
        self._closed = False

    # -- state --

    @property
    def total(self) -> int:
        return len(self._slots)

    @property
    def ready(self) -> int:
        """Workers that have warmed up and are alive (busy or idle)."""
        return sum(s.ready for s in self._slots)

    def pids(self) -> list[int]:
        """The pids of the ready workers (for tests and operators)."""
        return [s.pid for s in self._slots if s.ready and s.pid is not None]

    # -- lifecycle --

    def start(self) -> None:
        """Start every worker (each becomes available once warm) and the liveness watcher."""
        for slot in self._slots:
            self._spawn(slot)
        self._background(self._watch())

    def _background(self, coro: Any) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _spawn(self, slot: _Slot, delay_s: float = 0.0) -> None:
        """A new one-worker pool for the slot, and its probe."""
        slot.pool = ProcessPool(
            max_workers=1,
            initializer=init_worker,
            initargs=(os.getpid(), self._warm_steps, self._nice),
            context=self._ctx,
        )
        self._probe(slot, delay_s)

    def _probe(self, slot: _Slot, delay_s: float = 0.0) -> None:
        """Mark the slot not ready and wait (in the background) until its worker is warm."""
        slot.generation += 1
        slot.ready, slot.pid = False, None
        slot.built = set(self._warm_steps)  # a new worker: what its initializer builds
        self._background(self._warm(slot, slot.generation, delay_s))

    async def _warm(self, slot: _Slot, generation: int, delay_s: float) -> None:
        if delay_s:
            await asyncio.sleep(delay_s)
        pool = slot.pool
        assert pool is not None
        t0 = time.perf_counter()
        try:
            # the first schedule() starts the worker, which waits for the fork server: off the loop
            fut = await asyncio.to_thread(pool.schedule, worker_pid)
            pid = await asyncio.wait_for(asyncio.wrap_future(fut), self._start_timeout_s)
        except Exception as exc:  # start-up failed or hung: replace, backing off
            if self._closed or slot.generation != generation:
                return
            slot.failures += 1
            backoff = min(2.0**slot.failures, 30.0)
            log.error(
                "%s worker %d did not start (%s: %s); retrying in %.0f s",
                self.name,
                slot.index,
                type(exc).__name__,
                exc,
                backoff,
            )
            self._replaced("start")
            self._stop_pool(slot)
            self._spawn(slot, backoff)
            return
        if self._closed or slot.generation != generation:
            return
        slot.ready, slot.pid, slot.failures = True, pid, 0
        log.info(
            "%s worker %d ready",
            self.name,
            slot.index,
            extra={"pid": pid, "warm_s": round(time.perf_counter() - t0, 3)},
        )
        self._idle.put_nowait((slot, generation))

    async def _watch(self) -> None:
        """Replace ready workers that are gone (killed while idle, say), within ``_WATCH_S``."""
        while not self._closed:
            await asyncio.sleep(_WATCH_S)
            for slot in self._slots:
                if slot.ready and slot.pid is not None and not self._alive(slot):
                    self._lost(slot, slot.generation, "died", f"worker pid {slot.pid} is gone")

    @staticmethod
    def _alive(slot: _Slot) -> bool:
        assert slot.pid is not None and slot.pool is not None
        return _pid_alive(slot.pid) and slot.pool.active

    def _lost(self, slot: _Slot, generation: int, reason: str, detail: str) -> None:
        """The slot's worker is gone or going: wait for a warm replacement.

        pebble starts the replacement itself after a timeout or a death under a task; a pool it
        has marked broken (its idle worker died) is replaced whole.
        """
        if slot.generation != generation or self._closed:
            return  # already handled
        log.warning("replacing %s worker %d (%s)", self.name, slot.index, detail)
        self._replaced(reason)
        if slot.pool is not None and slot.pool.active:
            self._probe(slot)
        else:
            self._stop_pool(slot)
            self._spawn(slot)

    def _replaced(self, reason: str) -> None:
        if self._on_replace is not None:
            self._on_replace(self.name, reason)

    def _stop_pool(self, slot: _Slot) -> None:
        """Stop the slot's pool and its worker (SIGTERM, SIGKILL if need be), off the loop."""
        pool, slot.pool = slot.pool, None
        slot.ready, slot.pid = False, None
        if pool is not None:
            pool.stop()  # type: ignore[no-untyped-call]  # pebble leaves it unannotated
            threading.Thread(target=_join, args=(pool,), daemon=True).start()

    async def close(self) -> None:
        """Stop every worker and join them."""
        self._closed = True
        for task in list(self._tasks):
            task.cancel()
        pools = []
        for slot in self._slots:
            if slot.pool is not None:
                pools.append(slot.pool)
                slot.pool.stop()  # type: ignore[no-untyped-call]
            slot.pool, slot.ready, slot.pid = None, False, None
        await asyncio.gather(*(asyncio.to_thread(_join, p) for p in pools))

    # -- jobs --

    @asynccontextmanager
    async def admission(self, jobs: int = 1) -> AsyncIterator[None]:
        """Admit ``jobs`` jobs at once or raise WorkerOverloaded."""
        if self._closed or self.admitted + jobs > self.queue_limit:
            raise WorkerOverloaded(
                f"{self.admitted} {self.name} jobs in flight (limit {self.queue_limit}); "
                "retry later"
            )
        self.admitted += jobs
        try:
            yield
        finally:
            self.admitted -= jobs

    async def run(
        self,
        kind: str,
        timeout_s: float,
        fn: Callable[..., T],
        *args: Any,
        bulk: bool = False,
        steps: int | None = None,
    ) -> T:
        """Admit one job and run it (see ``execute``)."""
        async with self.admission():
            return await self.execute(kind, timeout_s, fn, *args, bulk=bulk, steps=steps)

    async def execute(
        self,
        kind: str,
        timeout_s: float,
        fn: Callable[..., T],
        *args: Any,
        bulk: bool = False,
        steps: int | None = None,
    ) -> T:
        """Run ``fn(*args)`` in a warm worker within ``timeout_s`` (call inside ``admission``).

        A ``bulk`` job first takes a place of ``bulk_limit``, held until the job ends. ``steps``
        is the step limit whose solvers the job uses: a worker that has not built them does so
        first, outside the job's deadline. Raises the planner's error, WorkerTimeout (the worker
        is killed and replaced), WorkerCrashed, or WorkerOverloaded when no place or worker is
        free within ``queue_wait_s``.
        """
        deadline = time.monotonic() + self._queue_wait_s
        place = None
        if bulk and self._bulk is not None:
            await self._wait(self._bulk.acquire(), deadline, f"no place for a {kind}")
            place = _Place(self._bulk)
        try:
            attempts = 0
            while True:
                slot, generation = await self._take(deadline)
                try:
                    if steps is not None and steps not in slot.built:
                        await self._build(slot, generation, steps)
                        # the slot went back to the idle queue; the queue wait starts afresh
                        deadline = time.monotonic() + self._queue_wait_s
                        continue
                    return await self._attempt(slot, generation, kind, timeout_s, fn, args, place)
                except _NotStarted as exc:
                    # the worker was found dead before it took the job: another one may take it
                    attempts += 1
                    if attempts == _ATTEMPTS:
                        raise WorkerCrashed(f"a {self.name} worker was lost; retry") from exc
        finally:
            if place is not None and not place.handed_over:
                place.release()

    async def _build(self, slot: _Slot, generation: int, steps: int) -> None:
        """Build the solvers of step limit ``steps`` on ``slot`` (a job of its own, on the
        start-up timeout: a build never counts against a request's deadline)."""
        await self._attempt(
            slot, generation, "warm-up", self._start_timeout_s, warm_up, (steps,), None
        )
        if slot.generation == generation:
            slot.built.add(steps)

    async def _attempt(
        self,
        slot: _Slot,
        generation: int,
        kind: str,
        timeout_s: float,
        fn: Callable[..., T],
        args: tuple[Any, ...],
        place: _Place | None,
    ) -> T:
        """Run the job on ``slot``; ``_NotStarted`` when its worker was gone before it began."""
        pool = slot.pool
        assert pool is not None  # a ready slot has a pool
        t0 = time.perf_counter()
        try:
            fut: Future[T | _Failed] = pool.schedule(call, (fn, *args), timeout=timeout_s)
        except RuntimeError as exc:  # pebble marked the pool broken since the watcher looked
            self._lost(slot, generation, "died", f"schedule failed: {exc}")
            raise _NotStarted from exc
        loop = asyncio.get_running_loop()
        if place is not None:
            place.handed_over = True  # the job's end frees it (``_settle``)

        def settled(f: Future[Any]) -> None:
            with suppress(RuntimeError):  # the loop may be closed by then
                loop.call_soon_threadsafe(self._settle, slot, generation, f, place)

        fut.add_done_callback(settled)
        # the job ends by pebble's deadline; shielded, so a caller that goes away leaves it running
        # to its end (or its deadline) instead of killing a warm worker
        wrapped = asyncio.wrap_future(fut)
        # a caller that went away no longer awaits it: mark its outcome seen (``_settle`` acts)
        wrapped.add_done_callback(_seen)
        try:
            result = await asyncio.wait_for(asyncio.shield(wrapped), timeout_s + _GRACE_S)
        except TimeoutError:  # pebble did not end it: end the pool ourselves
            if place is not None:
                place.release()
            self._lost_hard(slot, generation)
            self._observe(kind, t0, "timeout")
            raise self._timeout(kind, timeout_s) from None
        except FutureTimeout:
            self._observe(kind, t0, "timeout")
            raise self._timeout(kind, timeout_s) from None
        except BrokenProcessPool as exc:
            # a one-worker pool breaks when its worker dies with no task running: ours had not
            # started (it died under a job: ProcessExpired, below)
            if place is not None:
                place.handed_over = False  # still ours: ``execute`` tries another worker
            raise _NotStarted from exc
        except (ProcessExpired, CancelledError) as exc:
            self._observe(kind, t0, "crashed")
            raise WorkerCrashed(f"a {self.name} worker died during the job; retry") from exc
        except asyncio.CancelledError:
            raise
        except BaseException:
            self._observe(kind, t0, "error")  # the job raised (a bug); the worker is fine
            raise
        if isinstance(result, _Failed):
            self._observe(kind, t0, "error")
            raise result.rebuild()
        self._observe(kind, t0, "ok")
        return result

    def _timeout(self, kind: str, timeout_s: float) -> WorkerTimeout:
        return WorkerTimeout(f"the {kind} did not finish within its {timeout_s:g} s budget")

    def _observe(self, kind: str, t0: float, outcome: str) -> None:
        if self._observer is not None:
            self._observer(kind, time.perf_counter() - t0, outcome)

    async def _wait(self, aw: Any, deadline: float, what: str) -> Any:
        try:
            return await asyncio.wait_for(aw, max(deadline - time.monotonic(), 0.0))
        except TimeoutError:
            raise WorkerOverloaded(
                f"{what}: no {self.name} worker became free within {self._queue_wait_s:g} s; "
                "retry later"
            ) from None

    async def _take(self, deadline: float) -> tuple[_Slot, int]:
        """The next idle, warm, live slot (stale entries of replaced workers are dropped)."""
        while True:
            slot, generation = await self._wait(self._idle.get(), deadline, "queued")
            if slot.generation == generation and slot.ready:
                return slot, generation

    def _settle(self, slot: _Slot, generation: int, fut: Future[Any], place: _Place | None) -> None:
        """A job ended (on the loop): free its bulk place; give the slot back or replace it.

        A job that never started (its worker was gone, ``BrokenProcessPool``) keeps its place:
        ``execute`` tries it on another worker, and frees the place if it gives up.
        """
        started = not isinstance(None if fut.cancelled() else fut.exception(), BrokenProcessPool)
        if place is not None and started:
            place.release()
        if fut.cancelled():
            exc: BaseException | None = CancelledError()
        else:
            exc = fut.exception()
        if isinstance(exc, FutureTimeout):
            self._lost(slot, generation, "timeout", "a job overran its deadline")
        elif isinstance(exc, BrokenProcessPool):
            self._lost(slot, generation, "died", f"the worker died while idle ({exc})")
        elif isinstance(exc, ProcessExpired | CancelledError):
            self._lost(slot, generation, "crashed", f"the worker died under a job ({exc})")
        elif slot.generation == generation and not self._closed:
            self._idle.put_nowait((slot, generation))

    def _lost_hard(self, slot: _Slot, generation: int) -> None:
        """pebble did not end an overrunning job in time: throw the slot's pool away."""
        if slot.generation != generation or self._closed:
            return
        log.error(
            "%s worker %d did not stop at its deadline; replacing its pool", self.name, slot.index
        )
        self._replaced("timeout")
        self._stop_pool(slot)
        self._spawn(slot)


def _seen(fut: asyncio.Future[Any]) -> None:
    if not fut.cancelled():
        fut.exception()


def _join(pool: ProcessPool) -> None:
    with suppress(Exception):
        pool.join(timeout=10.0)
