"""Solver workers: CPU-heavy jobs run in processes, off the event loop, within a wall-time budget.

Why processes: a plan is 50-500 ms of IPOPT and shapely holding the GIL; in a thread it would stall
every other request (``/livez`` included). Why one single-process ``ProcessPoolExecutor`` per
worker slot rather than one pool of N: a solve that overruns its budget (IPOPT stuck in a callback,
say) is ended by killing *its* process, and only that slot is replaced; the other workers and
their jobs are untouched. Every new worker runs ``init_worker``, which builds the solvers of
``warm_steps`` once, and a slot takes work only after that.

Admission: at most ``queue_limit`` jobs are admitted at once (running plus waiting for a slot);
beyond that, and when no slot frees up within ``queue_wait_s``, ``WorkerOverloaded`` (503 with
Retry-After) sheds the load instead of piling it up.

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
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import asynccontextmanager, suppress
from dataclasses import dataclass
from typing import Any, TypeVar

from api.schemas import plan_out, simulation_out
from planner.errors import (
    FilterDiverged,
    InvalidGeometry,
    InvalidParameter,
    PlanInfeasible,
    PlannerError,
    SolverFailed,
)
from planner.planning import plan_with, warm_up
from planner.problem import PlanRequest
from planner.simulation import SimulationConfig, simulate

T = TypeVar("T")
log = logging.getLogger("api.workers")

_SERVER_POLL_S = 0.5  # [s] how often a worker checks that the service is still there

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
            return _Failed("SolverFailed", (exc.message, exc.status, exc.budget_exhausted))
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


def init_worker(server_pid: int, warm_steps: tuple[int, ...]) -> None:
    """Initializer of every worker: leave Ctrl-C to the server, end with it, build the solvers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_server(server_pid)
    for n in warm_steps:
        warm_up(n)


def worker_pid() -> int:
    """The first job of every worker: proves it has started and warmed up."""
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


class _Slot:
    """One worker process (a single-process executor) and its generation."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.executor: ProcessPoolExecutor | None = None
        self.generation = 0
        self.ready = False
        self.failures = 0


class WorkerPool:
    """``workers`` warm solver processes behind an admission limit."""

    def __init__(
        self,
        workers: int,
        *,
        warm_steps: tuple[int, ...],
        queue_limit: int,
        queue_wait_s: float,
        start_timeout_s: float,
        observer: JobObserver | None = None,
    ) -> None:
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(PRELOAD)
        self._warm_steps = warm_steps
        self.queue_limit = queue_limit
        self._queue_wait_s = queue_wait_s
        self._start_timeout_s = start_timeout_s
        self._observer = observer
        self._slots = [_Slot(i) for i in range(workers)]
        self._idle: asyncio.Queue[_Slot] = asyncio.Queue()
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

    # -- lifecycle --

    def start(self) -> None:
        """Start every worker; each becomes available once warm (in the background)."""
        for slot in self._slots:
            self._spawn(slot)

    def _spawn(self, slot: _Slot, delay_s: float = 0.0) -> None:
        slot.generation += 1
        slot.ready = False
        slot.executor = ProcessPoolExecutor(
            max_workers=1,
            mp_context=self._ctx,
            initializer=init_worker,
            initargs=(os.getpid(), self._warm_steps),
        )
        task = asyncio.get_running_loop().create_task(
            self._warm(slot, slot.executor, slot.generation, delay_s)
        )
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _warm(
        self, slot: _Slot, executor: ProcessPoolExecutor, generation: int, delay_s: float
    ) -> None:
        if delay_s:
            await asyncio.sleep(delay_s)
        t0 = time.perf_counter()
        try:
            # submit() starts the process, which waits for the fork server: not on the loop
            fut = await asyncio.to_thread(executor.submit, worker_pid)
            pid = await asyncio.wait_for(asyncio.wrap_future(fut), self._start_timeout_s)
        except Exception as exc:  # start-up failed or hung: replace, backing off
            if self._closed or slot.generation != generation:
                return
            slot.failures += 1
            backoff = min(2.0**slot.failures, 30.0)
            log.error(
                "worker %d did not start (%s: %s); retrying in %.0f s",
                slot.index,
                type(exc).__name__,
                exc,
                backoff,
            )
            self._kill(slot)
            self._spawn(slot, backoff)
            return
        if self._closed or slot.generation != generation:
            return
        slot.ready = True
        slot.failures = 0
        log.info(
            "worker %d ready",
            slot.index,
            extra={"pid": pid, "warm_s": round(time.perf_counter() - t0, 3)},
        )
        self._idle.put_nowait(slot)

    def _kill(self, slot: _Slot, *, wait: bool = False) -> ProcessPoolExecutor | None:
        """End the slot's process now (SIGKILL: a solver stuck in C ignores anything else).

        Returns the old executor; with ``wait`` it is not shut down here (``close`` joins it).
        """
        executor, slot.executor, slot.ready = slot.executor, None, False
        if executor is None:
            return None
        # the executor keeps its processes in a private mapping; there is no public kill
        for proc in list(executor._processes.values()):
            with suppress(ProcessLookupError, OSError, AttributeError):
                proc.kill()
        if not wait:
            executor.shutdown(wait=False, cancel_futures=True)
        return executor

    def _recycle(self, slot: _Slot, generation: int, reason: str) -> None:
        if slot.generation != generation or self._closed:
            return  # already replaced
        log.warning("replacing worker %d (%s)", slot.index, reason)
        self._kill(slot)
        self._spawn(slot)

    def _give_back(self, slot: _Slot, generation: int) -> None:
        if slot.generation == generation and not self._closed:
            self._idle.put_nowait(slot)

    async def close(self) -> None:
        """Stop every worker: idle ones exit, busy ones are killed; then join them all."""
        self._closed = True
        for task in list(self._tasks):
            task.cancel()
        idle = set()
        while not self._idle.empty():
            idle.add(self._idle.get_nowait().index)
        executors = []
        for slot in self._slots:
            if slot.index in idle:
                executors.append(slot.executor)
                slot.executor, slot.ready = None, False
            else:
                executors.append(self._kill(slot, wait=True))
        for executor in executors:
            if executor is not None:
                await asyncio.to_thread(executor.shutdown, wait=True, cancel_futures=True)

    # -- jobs --

    @asynccontextmanager
    async def admission(self, jobs: int = 1) -> AsyncIterator[None]:
        """Admit ``jobs`` jobs at once or raise WorkerOverloaded."""
        if self._closed or self.admitted + jobs > self.queue_limit:
            raise WorkerOverloaded(
                f"{self.admitted} solver jobs in flight (limit {self.queue_limit}); retry later"
            )
        self.admitted += jobs
        try:
            yield
        finally:
            self.admitted -= jobs

    async def run(self, kind: str, timeout_s: float, fn: Callable[..., T], *args: Any) -> T:
        """Admit one job and run it (see ``execute``)."""
        async with self.admission():
            return await self.execute(kind, timeout_s, fn, *args)

    async def execute(self, kind: str, timeout_s: float, fn: Callable[..., T], *args: Any) -> T:
        """Run ``fn(*args)`` in a worker within ``timeout_s`` (call inside ``admission``).

        Raises the planner's error, WorkerTimeout (the worker is killed and replaced),
        WorkerCrashed, or WorkerOverloaded when no worker is free within ``queue_wait_s``.
        """
        try:
            slot = await asyncio.wait_for(self._idle.get(), self._queue_wait_s)
        except TimeoutError:
            raise WorkerOverloaded(
                f"no solver worker became free within {self._queue_wait_s:g} s; retry later"
            ) from None
        generation = slot.generation
        executor = slot.executor
        assert executor is not None  # an idle slot always has a live executor
        t0 = time.perf_counter()
        outcome = "error"
        try:
            try:
                cfut: Future[T | _Failed] = executor.submit(call, fn, *args)
            except (BrokenProcessPool, RuntimeError) as exc:
                outcome = "crashed"
                self._recycle(slot, generation, f"submit failed: {exc}")
                raise WorkerCrashed("a solver worker was lost; retry") from exc
            try:
                # on timeout wait_for cancels the asyncio wrapper only: a running job cannot be
                # cancelled, which is why its process is killed
                result = await asyncio.wait_for(asyncio.wrap_future(cfut), timeout_s)
            except TimeoutError:
                outcome = "timeout"
                self._recycle(slot, generation, f"{kind} overran {timeout_s:g} s")
                raise WorkerTimeout(
                    f"the {kind} did not finish within its {timeout_s:g} s budget"
                ) from None
            except BrokenProcessPool as exc:
                outcome = "crashed"
                self._recycle(slot, generation, "process died")
                raise WorkerCrashed("a solver worker died during the job; retry") from exc
            except asyncio.CancelledError:
                # The caller went away: the job keeps its worker until it ends or overruns.
                self._release_later(slot, generation, cfut, timeout_s - (time.perf_counter() - t0))
                raise
            except BaseException:
                self._give_back(slot, generation)  # the job raised (a bug); the worker is fine
                raise
            self._give_back(slot, generation)
            if isinstance(result, _Failed):
                raise result.rebuild()
            outcome = "ok"
            return result
        finally:
            if self._observer is not None:
                self._observer(kind, time.perf_counter() - t0, outcome)

    def _release_later(
        self, slot: _Slot, generation: int, cfut: Future[Any], remaining_s: float
    ) -> None:
        loop = asyncio.get_running_loop()

        def done(_: Future[Any]) -> None:
            with suppress(RuntimeError):  # the loop may be closed by then
                loop.call_soon_threadsafe(self._give_back, slot, generation)

        cfut.add_done_callback(done)

        def overrun() -> None:
            if not cfut.done():
                self._recycle(slot, generation, "abandoned job overran its budget")

        loop.call_later(max(remaining_s, 0.0), overrun)
