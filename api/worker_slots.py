"""A lane's worker processes: starting them, knowing when each is warm, noticing one that died,
and replacing it (the jobs they run are handed out by ``api.workers``).

Each slot is a one-worker ``pebble.ProcessPool``. pebble gives per-task timeouts (the overrunning
worker is terminated and pebble starts a new one), runs ``api.jobs.init_worker`` in every worker
it starts, before the worker takes a task, and reports a worker that dies under a task
(``ProcessExpired``). Slots are one-worker pools, not one pool of N, because jobs are handed to a
slot only once it is known to be free and warm (the idle queue here): a job never waits in
pebble's queue, where it could not be withdrawn without killing the worker that picks it up.

A slot is ready (and counted by ``/readyz``) once its worker has answered a probe job
(``worker_pid``); the probe runs after the initializer, so a new worker, and every replacement
after a timeout or a crash, is warm before it takes work. A watcher checks every ready worker
several times a second: a worker that died while idle (``kill -9``, the OOM killer) is noticed
within about a second and replaced, and the slot does not count as ready meanwhile. (pebble marks
a one-worker pool whose idle worker died as broken; such a pool is replaced as a whole.) A worker
that does not start within the start-up timeout is replaced, backing off.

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
import threading
import time
from collections.abc import Callable, Coroutine
from contextlib import suppress
from typing import Any

from pebble import ProcessPool

from api.jobs import init_worker, worker_pid
from planner.planning.search import solvers_for

log = logging.getLogger("api.workers")

_WATCH_S = 0.25  # [s] how often the lane checks that its ready workers are alive

PRELOAD = ["api.jobs", "api.sessions"]
"""Modules the fork server imports once, so that workers start with them loaded."""

ReplacementObserver = Callable[[str, str], None]
"""Called when a worker is replaced, with (lane name, reason: timeout|crashed|died|start)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Slot:
    """One worker: a one-worker pebble pool, the worker's pid once warm, and its generation."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.pool: ProcessPool | None = None
        self.generation = 0
        """Bumped whenever the slot's worker is replaced: older idle entries and job ends of a
        previous worker are recognised as stale by it."""
        self.ready = False
        self.pid: int | None = None
        self.failures = 0
        self.built: set[tuple[int, str]] = set()
        """The solvers ``(steps, variant)`` this slot's current worker has built."""


class Slots:
    """The worker processes of one lane and the queue of those that are idle and warm."""

    def __init__(
        self,
        workers: int,
        *,
        name: str,
        warm_steps: tuple[int, ...],
        start_timeout_s: float,
        nice: int = 0,
        on_replace: ReplacementObserver | None = None,
    ) -> None:
        self.name = name
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(PRELOAD)
        self.warm_steps = warm_steps
        self.start_timeout_s = start_timeout_s
        self._nice = nice
        self._on_replace = on_replace
        self.slots = [Slot(i) for i in range(workers)]
        self.idle: asyncio.Queue[tuple[Slot, int]] = asyncio.Queue()
        """Slots whose worker is warm and free, with the generation they were free in."""
        self._tasks: set[asyncio.Task[None]] = set()
        self.closed = False

    @property
    def ready(self) -> int:
        """Workers that have warmed up and are alive (busy or idle)."""
        return sum(s.ready for s in self.slots)

    def pids(self) -> list[int]:
        """The pids of the ready workers."""
        return [s.pid for s in self.slots if s.ready and s.pid is not None]

    def start(self) -> None:
        """Start every worker (each becomes idle once warm) and the liveness watcher."""
        for slot in self.slots:
            self._spawn(slot)
        self._background(self._watch())

    def give_back(self, slot: Slot, generation: int) -> None:
        """A job of ``slot`` ended normally: the worker is idle again (unless replaced since)."""
        if slot.generation == generation and not self.closed:
            self.idle.put_nowait((slot, generation))

    def _background(self, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _spawn(self, slot: Slot, delay_s: float = 0.0) -> None:
        """A new one-worker pool for the slot, and its probe."""
        slot.pool = ProcessPool(
            max_workers=1,
            initializer=init_worker,
            initargs=(os.getpid(), self.warm_steps, self._nice),
            context=self._ctx,
        )
        self._probe(slot, delay_s)

    def _probe(self, slot: Slot, delay_s: float = 0.0) -> None:
        """Mark the slot not ready and wait (in the background) until its worker is warm."""
        slot.generation += 1
        slot.ready, slot.pid = False, None
        slot.built = {k for n in self.warm_steps for k in solvers_for(n)}  # its initializer's
        self._background(self._warm(slot, slot.generation, delay_s))

    async def _warm(self, slot: Slot, generation: int, delay_s: float) -> None:
        if delay_s:
            await asyncio.sleep(delay_s)
        pool = slot.pool
        assert pool is not None
        t0 = time.perf_counter()
        try:
            # the first schedule() starts the worker, which waits for the fork server: off the loop
            fut = await asyncio.to_thread(pool.schedule, worker_pid)
            pid = await asyncio.wait_for(asyncio.wrap_future(fut), self.start_timeout_s)
        except Exception as exc:  # start-up failed or hung: replace, backing off
            if self.closed or slot.generation != generation:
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
        if self.closed or slot.generation != generation:
            return
        slot.ready, slot.pid, slot.failures = True, pid, 0
        log.info(
            "%s worker %d ready",
            self.name,
            slot.index,
            extra={"pid": pid, "warm_s": round(time.perf_counter() - t0, 3)},
        )
        self.idle.put_nowait((slot, generation))

    async def _watch(self) -> None:
        """Replace ready workers that are gone (killed while idle, say), within ``_WATCH_S``."""
        while not self.closed:
            await asyncio.sleep(_WATCH_S)
            for slot in self.slots:
                if slot.ready and slot.pid is not None and not self._alive(slot):
                    self.lost(slot, slot.generation, "died", f"worker pid {slot.pid} is gone")

    @staticmethod
    def _alive(slot: Slot) -> bool:
        assert slot.pid is not None and slot.pool is not None
        return _pid_alive(slot.pid) and slot.pool.active

    def lost(self, slot: Slot, generation: int, reason: str, detail: str) -> None:
        """The slot's worker is gone or going: wait for a warm replacement.

        pebble starts the replacement itself after a timeout or a death under a task; a pool it
        has marked broken (its idle worker died) is replaced whole.
        """
        if slot.generation != generation or self.closed:
            return  # already handled
        log.warning("replacing %s worker %d (%s)", self.name, slot.index, detail)
        self._replaced(reason)
        if slot.pool is not None and slot.pool.active:
            self._probe(slot)
        else:
            self._stop_pool(slot)
            self._spawn(slot)

    def lost_hard(self, slot: Slot, generation: int) -> None:
        """pebble did not end an overrunning job in time: throw the slot's pool away."""
        if slot.generation != generation or self.closed:
            return
        log.error(
            "%s worker %d did not stop at its deadline; replacing its pool", self.name, slot.index
        )
        self._replaced("timeout")
        self._stop_pool(slot)
        self._spawn(slot)

    def _replaced(self, reason: str) -> None:
        if self._on_replace is not None:
            self._on_replace(self.name, reason)

    def _stop_pool(self, slot: Slot) -> None:
        """Stop the slot's pool and its worker (SIGTERM, SIGKILL if need be), off the loop."""
        pool, slot.pool = slot.pool, None
        slot.ready, slot.pid = False, None
        if pool is not None:
            pool.stop()  # type: ignore[no-untyped-call]  # pebble leaves it unannotated
            threading.Thread(target=_join, args=(pool,), daemon=True).start()

    async def close(self) -> None:
        """Stop every worker and join them."""
        self.closed = True
        for task in list(self._tasks):
            task.cancel()
        pools = []
        for slot in self.slots:
            if slot.pool is not None:
                pools.append(slot.pool)
                slot.pool.stop()  # type: ignore[no-untyped-call]
            slot.pool, slot.ready, slot.pid = None, False, None
        await asyncio.gather(*(asyncio.to_thread(_join, p) for p in pools))


def _join(pool: ProcessPool) -> None:
    with suppress(Exception):
        pool.join(timeout=10.0)
