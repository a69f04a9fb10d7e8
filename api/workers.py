"""Worker lanes: CPU-heavy jobs run in warm processes, off the event loop, within a deadline.

Why processes: a plan is 50-500 ms of IPOPT and shapely holding the GIL; in a thread it would stall
every other request (``/livez`` included). The service runs two ``WorkerPool`` lanes: the solver
lane (plans, compares, session starts, simulations) and the tracking lane (session measurements),
so a measurement never queues behind a solve. This module decides who runs when; the processes
themselves (start-up, warmth, liveness, replacement) are ``api.worker_slots``', and what runs in
them is ``api.jobs``'.

Solver builds never count against a job's deadline. Every worker builds the solvers of
``warm_steps`` in its initializer and builds nothing on demand (``nlp.build_on_demand``); a job
names the solver set it needs (``solvers``: step limit, bends, keep-out zones), and a slot that
has not built its solvers (``search.set_solvers``) first builds them as a job of its own, under
the start-up timeout, before the job itself starts on its deadline. The diagnosis's probes of
an infeasible request, and any other solver a job finds missing, come the same way: the job
stops with ``SolversNotBuilt``, the slot builds them and the job runs again, to the answer a
worker that had them all along gives. The slot remembers what it has built (a replacement
starts again from ``warm_steps``).

Admission: at most ``queue_limit`` jobs are admitted at once (running plus waiting for a slot);
beyond that, and when no slot frees up within ``queue_wait_s``, ``WorkerOverloaded`` (503 with
Retry-After) sheds the load instead of piling it up. Bulk jobs (simulations, compare variants)
also hold one of ``bulk_limit`` places while they run, so they never take every slot of the
solver lane and a plan always finds a worker.

The errors::

    WorkerError
    ├── WorkerOverloaded   too many jobs admitted, or no worker free in time
    ├── WorkerTimeout      a job overran its deadline (its worker is replaced)
    └── WorkerCrashed      a worker died under a job
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import CancelledError, Future
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from contextlib import asynccontextmanager, suppress
from typing import Any, TypeVar

from pebble import ProcessExpired

from api.jobs import FailedJob, call
from api.worker_slots import ReplacementObserver, Slot, Slots
from planner.model.errors import SolversNotBuilt
from planner.planning.nlp import build
from planner.planning.search import SolverSet, set_solvers, solvers_for

T = TypeVar("T")
log = logging.getLogger("api.workers")

_GRACE_S = 5.0  # [s] past a job's deadline, how long pebble may take to end it before we do
_BUILD_ROUNDS = 3  # builds a job may ask for (SolversNotBuilt) before that is taken for a bug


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

JobObserver = Callable[[str, float, str], None]
"""Called after every job with (kind, duration [s], outcome: ok|error|timeout|crashed)."""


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


def probes_for(
    solvers: SolverSet | None, keys: tuple[tuple[int, str], ...]
) -> set[tuple[int, str]]:
    """The diagnosis's probes that a job missing ``keys`` will ask for next, built at once: of
    its solver set, those of the family (with or without zones) of each missing solver."""
    if solvers is None:
        return set()
    steps, bend, _ = solvers
    families = {variant.endswith("-zones") for _, variant in keys}
    return {k for z in families for k in solvers_for(steps, bend=bend, zones=z)}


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
        self._slots = Slots(
            workers,
            name=name,
            warm_steps=warm_steps,
            start_timeout_s=start_timeout_s,
            nice=nice,
            on_replace=on_replace,
        )
        self.queue_limit = queue_limit
        self._queue_wait_s = queue_wait_s
        self._observer = observer
        self.bulk_limit = bulk_limit
        self._bulk = None if bulk_limit is None else asyncio.Semaphore(bulk_limit)
        self.admitted = 0
        """Jobs admitted (running or waiting for a worker)."""
        self.running = 0
        """Jobs handed to a worker and not ended yet (solver builds included)."""

    # -- state --

    @property
    def total(self) -> int:
        return len(self._slots.slots)

    @property
    def ready(self) -> int:
        """Workers that have warmed up and are alive (busy or idle)."""
        return self._slots.ready

    def pids(self) -> list[int]:
        """The pids of the ready workers (for tests and operators)."""
        return self._slots.pids()

    # -- lifecycle --

    def start(self) -> None:
        """Start every worker (each becomes available once warm) and the liveness watcher."""
        self._slots.start()

    async def close(self) -> None:
        """Stop every worker and join them."""
        await self._slots.close()

    # -- jobs --

    @asynccontextmanager
    async def admission(self, jobs: int = 1) -> AsyncIterator[None]:
        """Admit ``jobs`` jobs at once or raise WorkerOverloaded."""
        if self._slots.closed or self.admitted + jobs > self.queue_limit:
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
        solvers: SolverSet | None = None,
    ) -> T:
        """Admit one job and run it (see ``execute``)."""
        async with self.admission():
            return await self.execute(kind, timeout_s, fn, *args, bulk=bulk, solvers=solvers)

    async def execute(
        self,
        kind: str,
        timeout_s: float,
        fn: Callable[..., T],
        *args: Any,
        bulk: bool = False,
        solvers: SolverSet | None = None,
    ) -> T:
        """Run ``fn(*args)`` in a warm worker within ``timeout_s`` (call inside ``admission``).

        A ``bulk`` job first takes a place of ``bulk_limit``, held until the job ends. ``solvers``
        is the solver set the job uses (``planner.planning.search.solver_set``): a worker that
        has not built it does so first, outside the job's deadline. Raises the planner's error,
        WorkerTimeout (the worker is killed and replaced), WorkerCrashed, or WorkerOverloaded
        when no place or worker is free within ``queue_wait_s``.
        """
        deadline = time.monotonic() + self._queue_wait_s
        place = None
        if bulk and self._bulk is not None:
            await self._wait(self._bulk.acquire(), deadline, f"no place for a {kind}")
            place = _Place(self._bulk)
        needed: set[tuple[int, str]] = set()
        if solvers is not None:
            needed |= set(set_solvers(solvers, probes=False))
        try:
            attempts = rounds = 0
            while True:
                slot, generation = await self._take(deadline)
                try:
                    if missing := needed - slot.built:
                        await self._build(slot, generation, tuple(sorted(missing)))
                        # the slot went back to the idle queue; the queue wait starts afresh
                        deadline = time.monotonic() + self._queue_wait_s
                        continue
                    return await self._attempt(slot, generation, kind, timeout_s, fn, args, place)
                except SolversNotBuilt as exc:
                    rounds += 1
                    if rounds > _BUILD_ROUNDS:
                        raise
                    if slot.generation == generation:
                        slot.built -= set(exc.keys)  # the worker knows better than our record
                    needed |= set(exc.keys) | probes_for(solvers, exc.keys)
                    deadline = time.monotonic() + self._queue_wait_s
                except _NotStarted as exc:
                    # the worker was found dead before it took the job: another one may take it
                    attempts += 1
                    if attempts == _ATTEMPTS:
                        raise WorkerCrashed(f"a {self.name} worker was lost; retry") from exc
        finally:
            if place is not None and not place.handed_over:
                place.release()

    async def _build(self, slot: Slot, generation: int, keys: tuple[tuple[int, str], ...]) -> None:
        """Build the solvers ``keys`` on ``slot`` (a job of its own, on the start-up timeout: a
        build never counts against a request's deadline)."""
        timeout_s = self._slots.start_timeout_s
        await self._attempt(slot, generation, "warm-up", timeout_s, build, (keys,), None)
        if slot.generation == generation:
            slot.built |= set(keys)

    async def _attempt(
        self,
        slot: Slot,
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
            fut: Future[T | FailedJob] = pool.schedule(call, (fn, *args), timeout=timeout_s)
        except RuntimeError as exc:  # pebble marked the pool broken since the watcher looked
            self._slots.lost(slot, generation, "died", f"schedule failed: {exc}")
            raise _NotStarted from exc
        self.running += 1  # until ``_settle``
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
            self._slots.lost_hard(slot, generation)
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
        except SolversNotBuilt:
            if place is not None:
                place.handed_over = False  # still ours (``_settle``): the job runs again
            self._observe(kind, t0, "needs-solvers")  # built next, outside the deadline
            raise
        except BaseException:
            self._observe(kind, t0, "error")  # the job raised (a bug); the worker is fine
            raise
        if isinstance(result, FailedJob):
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

    async def _take(self, deadline: float) -> tuple[Slot, int]:
        """The next idle, warm, live slot (stale entries of replaced workers are dropped)."""
        while True:
            slot, generation = await self._wait(self._slots.idle.get(), deadline, "queued")
            if slot.generation == generation and slot.ready:
                return slot, generation

    def _settle(self, slot: Slot, generation: int, fut: Future[Any], place: _Place | None) -> None:
        """A job ended (on the loop): free its bulk place; give the slot back or replace it.

        A job that never started (its worker was gone, ``BrokenProcessPool``) or stopped for a
        solver build (``SolversNotBuilt``) keeps its place: ``execute`` runs it again, and frees
        the place if it gives up.
        """
        self.running -= 1
        ended = None if fut.cancelled() else fut.exception()
        started = not isinstance(ended, BrokenProcessPool | SolversNotBuilt)
        if place is not None and started:
            place.release()
        if fut.cancelled():
            exc: BaseException | None = CancelledError()
        else:
            exc = fut.exception()
        if isinstance(exc, FutureTimeout):
            self._slots.lost(slot, generation, "timeout", "a job overran its deadline")
        elif isinstance(exc, BrokenProcessPool):
            self._slots.lost(slot, generation, "died", f"the worker died while idle ({exc})")
        elif isinstance(exc, ProcessExpired | CancelledError):
            self._slots.lost(slot, generation, "crashed", f"the worker died under a job ({exc})")
        else:
            self._slots.give_back(slot, generation)


def _seen(fut: asyncio.Future[Any]) -> None:
    if not fut.cancelled():
        fut.exception()
