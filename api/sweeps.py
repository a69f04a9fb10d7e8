"""Sweeps on a Dask cluster: the ``RunMap`` of ``planner.sim.sweeps`` over Dask futures.

``roadheader compare`` (variants x seeds) and ``roadheader tune`` (candidates x seeds) hand their
batch of closed-loop runs to a ``RunMap``; ``sweep_map`` picks it:

- ``--scheduler tcp://HOST:8786`` (or ``ROADHEADER_DASK_SCHEDULER``): a running Dask cluster
  (``dask scheduler`` and ``dask worker ... --nthreads 1``; docs/deployment.md);
- ``--workers N``: a ``distributed.LocalCluster`` of N single-threaded worker processes on this
  machine, started for the command and stopped after it;
- neither: ``serial_map``, in this process, as before (Dask is not even imported).

``POST /v1/plans/compare`` plans its variants on the cluster of ``ROADHEADER_DASK_SCHEDULER``
when it is set (``ServiceCluster``), else on the solver lane's workers.

Every map gives the same results for the same seeds: a run reads no clock and shares no state
with another, and ``DaskMap`` returns the results in the items' order. Planner errors do not
survive pickling, so a run's error comes back as a ``FailedJob`` record and is raised again here.
The workers import the project's modules by name: install the project on them, or start them
with it on ``PYTHONPATH``. One thread per worker: the runs hold the GIL (shapely,
numpy) and a worker's solvers serve one solve at a time.

The errors::

    SweepError              (CLI: exit 2, one line)
    └── ClusterUnreachable  no Dask scheduler answered at the address, or it went away
    ClusterUnavailable      the service's 503 (a WorkerError): its scheduler cannot be reached
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Any, TypeVar

from api.jobs import FailedJob, call
from api.workers import WorkerCrashed, WorkerTimeout
from planner.model.errors import PlannerError
from planner.sim.sweeps import RunMap, serial_map

if TYPE_CHECKING:
    from distributed import Client

T = TypeVar("T")
R = TypeVar("R")

CONNECT_TIMEOUT_S = 10.0
"""How long a command tries to reach the Dask scheduler before it gives up [s]."""
MAX_LOCAL_WORKERS = 64
"""Most worker processes ``--workers`` starts."""


class SweepError(Exception):
    """Root of the sweeps' own errors."""


class ClusterUnreachable(SweepError):
    """No Dask scheduler answered at the address in time, or the cluster went away mid-sweep."""


class ClusterUnavailable(WorkerCrashed):
    """The service's Dask scheduler cannot be reached (503, retry later)."""


def _require_distributed() -> None:
    """SweepError (one line, saying what to install) when Dask's distributed is missing."""
    try:
        import distributed  # noqa: F401
    except ImportError as exc:
        raise SweepError(
            "Dask is not installed: pip install 'roadheader-planner[dask]' (dask[distributed])"
        ) from exc


def _line(exc: BaseException) -> str:
    """The first line of an error's message (the CLI prints one line)."""
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def _comm_errors() -> tuple[type[BaseException], ...]:
    """What Dask raises when its scheduler or workers go away or never answer (OSError: no
    connection)."""
    from distributed import KilledWorker
    from distributed.comm.core import CommClosedError

    return (OSError, TimeoutError, CommClosedError, KilledWorker)


# --- the map over futures ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Raised:
    """The planner error an item raised on a worker (a record that pickles; a ``FailedJob`` the
    function returned is a result like any other)."""

    failure: FailedJob


def _run(fn: Callable[[T], R], item: T) -> R | _Raised:
    """``fn(item)`` on a worker; a planner error comes back as ``_Raised``."""
    try:
        return fn(item)
    except PlannerError as exc:
        return _Raised(FailedJob.of(exc))


class DaskMap:
    """A ``RunMap`` over a ``distributed.Client``: one future per item, results in the items'
    order, ``on_result`` as each future completes (``distributed.as_completed``)."""

    def __init__(self, client: Client) -> None:
        self.client = client

    def __call__(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        on_result: Callable[[R], None] | None = None,
    ) -> list[R]:
        from distributed import as_completed
        from distributed.client import ClosedClientError

        if not items:
            return []
        # pure=False: every item is its own task, even two equal ones (no result shared by key)
        futures = self.client.map(partial(_run, fn), list(items), pure=False)
        where = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(futures)
        try:
            done = as_completed(futures, loop=self.client.loop, with_results=True)
            for future, value in done:
                results[where[future.key]] = value
                if on_result is not None and not isinstance(value, _Raised):
                    on_result(value)
        except _comm_errors() as exc:
            raise ClusterUnreachable(
                f"the Dask cluster failed during the sweep ({type(exc).__name__}): {_line(exc)}"
            ) from exc
        finally:  # a no-op for the finished ones; frees the rest (a sweep cut off by a deadline)
            with suppress(*_comm_errors(), ClosedClientError):  # the client closed under us
                self.client.cancel(futures)
        for value in results:  # the first failing item's error, as serial_map would raise it
            if isinstance(value, _Raised):
                raise value.failure.rebuild()
        return results


def connect(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> Client:
    """A client of the Dask scheduler at ``address`` (``tcp://HOST:PORT``).

    Raises ClusterUnreachable (one line, naming the address) when the address is malformed or
    no scheduler answers within ``timeout_s``.
    """
    from distributed import Client

    try:
        return Client(address, timeout=timeout_s, set_as_default=False)
    except ValueError as exc:  # dask's own: "unknown address scheme ...", "missing port ..."
        raise ClusterUnreachable(
            f"invalid Dask scheduler address {address!r}: {_line(exc)}"
        ) from exc
    except _comm_errors() as exc:
        raise ClusterUnreachable(
            f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s "
            f"({type(exc).__name__}); is `dask scheduler` running there?"
        ) from exc


@contextmanager
def sweep_map(
    scheduler: str | None = None,
    workers: int | None = None,
    timeout_s: float = CONNECT_TIMEOUT_S,
) -> Iterator[RunMap]:
    """The ``RunMap`` of a sweep: on the cluster at ``scheduler``, else on a LocalCluster of
    ``workers`` processes (stopped at the end), else in this process (``serial_map``)."""
    if scheduler is not None or workers is not None:
        _require_distributed()
    if scheduler is not None:
        client = connect(scheduler, timeout_s)
        try:
            yield DaskMap(client)
        finally:
            client.close()
        return
    if workers is None:
        yield serial_map
        return
    if not 1 <= workers <= MAX_LOCAL_WORKERS:
        raise SweepError(f"workers: must be in [1, {MAX_LOCAL_WORKERS}], got {workers}")
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        # no dashboard, but the scheduler's HTTP routes still listen: on a free port, not 8787
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    )
    try:
        client = Client(cluster, set_as_default=False)
        try:
            yield DaskMap(client)
        finally:
            client.close()
    finally:
        cluster.close()


# --- the service's cluster ---------------------------------------------------------------------


class ServiceCluster:
    """The service's Dask scheduler (``ROADHEADER_DASK_SCHEDULER``), connected on first use and
    again after it went away; ``POST /v1/plans/compare`` plans its variants here."""

    def __init__(self, address: str, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        _require_distributed()  # at start-up, not on the first comparison
        self.address = address
        self._connect_timeout_s = connect_timeout_s
        self._client: Client | None = None
        self._lock = asyncio.Lock()

    async def _connected(self) -> Client:
        from distributed import Client

        unreachable: tuple[type[BaseException], ...] = (*_comm_errors(), ValueError)
        async with self._lock:
            if self._client is None:
                try:
                    self._client = await Client(
                        self.address,
                        asynchronous=True,
                        timeout=self._connect_timeout_s,
                        set_as_default=False,
                    )
                except unreachable as exc:
                    raise ClusterUnavailable(
                        f"the Dask scheduler at {self.address} cannot be reached; retry later"
                    ) from exc
            return self._client

    async def map(
        self, fn: Callable[..., T], calls: Sequence[tuple[Any, ...]], timeout_s: float
    ) -> list[T | PlannerError]:
        """``fn(*args)`` for every ``args`` of ``calls`` on the cluster, in order; a planner error
        is returned in its call's place. WorkerTimeout when they are not all done within
        ``timeout_s`` (the unfinished ones are cancelled), ClusterUnavailable when the
        scheduler cannot be reached."""
        from distributed.client import ClosedClientError

        client = await self._connected()
        futures = [client.submit(call, fn, *args, pure=False) for args in calls]
        try:
            values = await asyncio.wait_for(client.gather(futures), timeout_s)
        except TimeoutError:
            raise WorkerTimeout(
                f"the cluster did not finish the {len(calls)} jobs within {timeout_s:g} s"
            ) from None
        except _comm_errors() as exc:
            await self._drop()
            raise ClusterUnavailable(
                f"the Dask scheduler at {self.address} went away; retry later"
            ) from exc
        finally:
            with suppress(*_comm_errors(), ClosedClientError):  # dropped above: nothing to free
                await client.cancel(futures)
        return [v.rebuild() if isinstance(v, FailedJob) else v for v in values]

    async def _drop(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            await client.close()

    async def close(self) -> None:
        """Close the connection (the service's lifespan ends)."""
        await self._drop()
