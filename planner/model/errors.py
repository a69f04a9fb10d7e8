"""Errors raised by the planner core.

The hierarchy::

    PlannerError
    ├── InvalidParameter   (also a ValueError) a parameter is out of its physical range
    ├── InvalidGeometry    the scene cannot be built (e.g. corridor narrower than the machine)
    ├── PlanInfeasible     no plan satisfies the requirements; names them and a relaxation
    ├── SolverFailed       IPOPT did not converge for a reason other than infeasibility
    │                      (deterministic: solves are bounded by iterations, not time; but
    │                      ``retryable`` when IPOPT's status is the machine's, e.g. memory)
    └── FilterDiverged     the state estimator produced a non-finite state

    SolversNotBuilt        (not a PlannerError) a solver the work needs is not built, in a
                           process that builds none on demand (``nlp.build_on_demand``)

``api/`` is the one place that turns these into HTTP problem details.
"""

from __future__ import annotations

from dataclasses import dataclass


class PlannerError(Exception):
    """Root of every error the planner core raises."""


class InvalidParameter(PlannerError, ValueError):
    """A parameter is outside its physical or numerical range."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class InvalidGeometry(PlannerError):
    """The scene cannot be built, for example a corridor narrower than the vehicle."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


@dataclass(frozen=True)
class Relaxation:
    """One requirement that blocks a plan, and the value from which it would be feasible.

    ``feasible_from`` is None when no relaxation of that requirement alone was found.
    """

    requirement: str  #: request field path, e.g. ``requirements.head_may_cross_centre_line``
    current: float | bool | None
    feasible_from: float | bool | None
    unit: str  #: unit of ``current`` and ``feasible_from`` ("m", "deg", "steps", "")
    message: str
    alone: bool = True
    """True when relaxing this requirement alone (to ``feasible_from``) makes the plan feasible;
    False when no single one suffices and all the ``alone=False`` entries are needed together."""


class PlanInfeasible(PlannerError):
    """No plan satisfies the requirements; ``blocking`` lists them with relaxations."""

    def __init__(self, message: str, blocking: tuple[Relaxation, ...]) -> None:
        super().__init__(message)
        self.message = message
        self.blocking = blocking


MACHINE_STATUSES = frozenset(
    {
        "Insufficient_Memory",
        "Unrecoverable_Exception",
        "NonIpopt_Exception_Thrown",
        "Maximum_CpuTime_Exceeded",
        "Maximum_WallTime_Exceeded",
    }
)
"""IPOPT return statuses that tell of the process rather than the problem: memory, an
exception thrown in the linear solver or CasADi, a time cap (none is set; if one were, it would
depend on the load). The same request may well succeed on another try, unlike every other
failure of a solver bounded by iterations."""


class SolverFailed(PlannerError):
    """IPOPT gave no converged, verified plan: numerics or the iteration cap, never time."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.message = message
        self.status = status

    @property
    def retryable(self) -> bool:
        """Whether a retry may succeed: the status is the machine's (``MACHINE_STATUSES``)."""
        return self.status in MACHINE_STATUSES


class FilterDiverged(PlannerError):
    """The state estimator produced a non-finite state or covariance."""


class SolversNotBuilt(RuntimeError):
    """A solver the work needs is not built, and this process builds none on demand.

    Not a :class:`PlannerError` on purpose: nothing that handles a planner's verdict (a
    tracker's replan, a tuning trial) may take it for one. The service's workers build no solver
    inside a request's deadline (``planner.planning.nlp.build_on_demand``); the worker pool
    builds ``keys`` outside it and runs the job again, which then gives the same answer as a
    process that had them all along.
    """

    def __init__(self, keys: tuple[tuple[int, str], ...]) -> None:
        super().__init__(keys)
        self.keys = keys

    def __str__(self) -> str:
        return "solvers not built: " + ", ".join(f"{v} at {n} steps" for n, v in self.keys)
