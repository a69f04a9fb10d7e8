"""What runs inside a worker process: its initializer, the warm-up probe, the job wrapper, and
the plan and simulation jobs (the session jobs are in ``api.sessions``).

Jobs are module-level functions with plain picklable arguments and results: planner dataclasses
in, the wire model's JSON text out (JSON text crosses the process boundary far faster than a
pickled pydantic model; the event loop validates it against the route's response model). Planner
errors do not survive pickling (their ``__init__`` takes other arguments than
``Exception.args``), so ``call`` returns them as a ``FailedJob`` record that the event-loop side
(``api.workers``) turns back into the planner error.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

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
from planner.planning.nlp import build_on_demand
from planner.planning.search import plan_with, warm_up
from planner.sim.simulation import SimulationConfig, simulate

T = TypeVar("T")

_SERVER_POLL_S = 0.5  # [s] how often a worker checks that the service is still there


@dataclass(frozen=True)
class FailedJob:
    """A planner error raised by a job, in a form that pickles."""

    kind: str
    args: tuple[Any, ...]

    @staticmethod
    def of(exc: PlannerError) -> FailedJob:
        if isinstance(exc, InvalidParameter | InvalidGeometry):
            return FailedJob(type(exc).__name__, (exc.field, exc.message))
        if isinstance(exc, PlanInfeasible):
            return FailedJob("PlanInfeasible", (exc.message, exc.blocking))
        if isinstance(exc, SolverFailed):
            return FailedJob("SolverFailed", (exc.message, exc.status))
        if isinstance(exc, FilterDiverged):
            return FailedJob("FilterDiverged", (str(exc),))
        return FailedJob("PlannerError", (str(exc),))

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
    priority by ``nice``, build the solvers of ``warm_steps`` (and then none on demand)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # pebble ends an overrunning worker with SIGTERM; its own handler would wait for IPOPT to
    # return to Python, the default action ends the process at once
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_server(server_pid)
    if nice:
        os.nice(nice)
    for n in warm_steps:
        warm_up(n)
    build_on_demand(False)  # no build inside a job's deadline: the pool builds (api.workers)


def worker_pid() -> int:
    """The probe job of every new worker: it runs after the warm-up, so its answer means warm."""
    return os.getpid()


def call(fn: Callable[..., T], *args: Any) -> T | FailedJob:
    """Run a job in the worker; planner errors come back as ``FailedJob``."""
    try:
        return fn(*args)
    except PlannerError as exc:
        return FailedJob.of(exc)


def plan_job(request: PlanRequest, planner: str, plan_id: str) -> str:
    """Plan ``request`` with ``planner``; the PlanOut JSON."""
    return plan_out(plan_with(request, planner), plan_id).model_dump_json()


def simulate_job(config: SimulationConfig, plan_id: str) -> str:
    """One closed-loop run; the SimulationOut JSON."""
    return simulation_out(simulate(config), plan_id).model_dump_json()
