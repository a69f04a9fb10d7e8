"""Service settings: the one place the environment is read.

Every field can be set by an environment variable with the prefix ``ROADHEADER_`` (for example
``ROADHEADER_DATABASE_PATH=/data/roadheader.sqlite3``, ``ROADHEADER_API_KEY=...``,
``ROADHEADER_WARM_STEPS=[15,20]``). Nothing here is read at import: ``load_settings()`` reads the
environment when the app is built (``api.main``), and tests pass a ``Settings`` of their own to
``create_app``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, ValidationError, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from planner.model.problem import MAX_STEPS_CAP

LogLevel = Literal["DEBUG", "INFO", "WARNING", "ERROR"]
POSTGRES_SCHEMES = ("postgresql", "postgres")
"""URL schemes ``database_url`` takes (libpq's two names for PostgreSQL)."""


class Settings(BaseSettings):
    """Configuration of one service process."""

    model_config = SettingsConfigDict(env_prefix="ROADHEADER_", extra="ignore", frozen=True)

    database_path: Path = Path("./roadheader.sqlite3")
    """SQLite file of the session ledger (created with its schema if missing); not used when
    ``database_url`` is set."""
    database_url: SecretStr | None = None
    """PostgreSQL URL of the session ledger, ``postgresql://user:password@host:5432/dbname``
    (``postgres://`` too). When set, the ledger is there instead of in ``database_path``, and
    several service processes on that database act as one service (docs/deployment.md).
    Unset (the default): the SQLite file."""
    api_key: SecretStr | None = None
    """When set, every /v1/* request needs ``Authorization: Bearer KEY`` or ``X-API-Key: KEY``.
    Surrounding whitespace is stripped; set but empty (or only whitespace) is refused."""
    max_body_bytes: Annotated[int, Field(ge=1, le=64 * 2**20)] = 2**20
    """Largest request body accepted [bytes]; larger ones get 413."""
    solver_workers: Annotated[int, Field(ge=1, le=64)] = 2
    """Worker processes for plans, compares, session starts and simulations (one per core is
    the sensible maximum). Simulations and compare variants run on at most
    ``solver_workers - 1`` of them at once (at least 1), so that a plan finds a worker."""
    tracking_workers: Annotated[int, Field(ge=1, le=16)] = 1
    """Worker processes of the tracking lane: session measurements run there only, so they
    never queue behind a solve."""
    tracking_queue_limit: Annotated[int, Field(ge=0, le=10_000)] = 16
    """Most measurements admitted at once in the tracking lane (running and waiting); more
    get 503 overloaded."""
    solver_nice: Annotated[int, Field(ge=0, le=19)] = 0
    """CPU niceness added to the solver workers (not the tracking ones), so that a measurement
    gets a core ahead of a long solve (0 leaves it unchanged, the default: a niced solver worker
    starves behind the other programs of a busy machine, and the tracking lane meets its latency
    target without it, docs/benchmarks.md)."""
    solve_timeout_s: Annotated[float, Field(gt=0.0, le=600.0)] = 5.0
    """Wall-time budget of one plan, compare variant, session start or measurement [s]; past it
    the worker is killed and replaced, and the request gets 503 solver-timeout."""
    simulate_timeout_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 30.0
    """Wall-time budget of one closed-loop simulation [s]."""
    queue_limit: Annotated[int, Field(ge=0, le=10_000)] = 16
    """Most solver jobs admitted at once, running and waiting together; more get 503
    overloaded (0 turns solver work away entirely, for draining a node)."""
    queue_wait_s: Annotated[float, Field(gt=0.0, le=600.0)] = 10.0
    """Longest an admitted job waits for a free worker (in either lane) before it gets 503
    overloaded [s]."""
    retry_after_s: Annotated[int, Field(ge=1, le=3600)] = 2
    """Value of the Retry-After header on 503 answers [s]."""
    warm_steps: tuple[Annotated[int, Field(ge=1, le=MAX_STEPS_CAP)], ...] = (15,)
    """Step limits whose solvers every worker builds before it takes work (other step limits
    are built on first use, about 0.2-1 s each, then cached in that worker)."""
    worker_start_timeout_s: Annotated[float, Field(gt=0.0, le=600.0)] = 120.0
    """How long a new worker may take to start and warm up before it is replaced [s]."""
    log_level: LogLevel = "INFO"
    dask_scheduler: str | None = None
    """Address of a Dask scheduler (``tcp://HOST:8786``): ``POST /v1/plans/compare`` then plans
    its variants on that cluster instead of the solver lane (unset, the default: the solver
    lane; docs/deployment.md). ``roadheader compare`` and ``tune`` take it as ``--scheduler``."""

    # --- OPC UA face (api/opcua; docs/deployment.md) ---
    opcua_endpoint: str = "opc.tcp://127.0.0.1:4840/roadheader"
    """Endpoint URL the OPC UA server listens on (``roadheader opcua``, or beside HTTP)."""
    opcua_machines: tuple[Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")], ...] = ("rh1",)
    """Machines served, each an object ``Objects/Roadheaders/<name>`` (a JSON list)."""
    opcua_session: dict[str, Any] = {}
    """``POST /v1/sessions`` body (JSON) that ``StartCorrection`` completes with its start pose;
    ``plan_request.start`` is left out."""
    opcua_certificate_path: Path | None = None
    """Server certificate (DER or PEM) for Basic256Sha256."""
    opcua_private_key_path: Path | None = None
    """The certificate's private key (PEM)."""
    opcua_trusted_clients_path: Path | None = None
    """Directory of the client certificates (or their CAs; DER or PEM) allowed to connect;
    unset: any client certificate is accepted."""
    opcua_allow_insecure: bool = False
    """Also serve security policy None (without a certificate, the only policy)."""
    opcua_with_http: bool = False
    """Run the OPC UA server in the HTTP service's process, on its event loop (it needs a
    certificate, or ``opcua_allow_insecure``)."""
    opcua_bindings_path: Path | None = None
    """JSON file naming each machine's session (default: beside the database file)."""

    @field_validator("api_key", mode="before")
    @classmethod
    def _stripped_key(cls, value: object) -> object:
        # A key pasted with a newline or spaces would lock everyone out; an empty one would
        # look configured and guard nothing. Unset is the way to run without a key.
        if isinstance(value, str):
            value = value.strip()
            if not value:
                raise ValueError("set but empty (or blank); unset it to run without a key")
        return value

    @field_validator("database_url", mode="before")
    @classmethod
    def _postgres_url(cls, value: object) -> object:
        # The messages name the scheme at most: the rest of a URL may hold its password.
        if isinstance(value, SecretStr):
            value = value.get_secret_value()
        if not isinstance(value, str):
            return value
        value = value.strip()
        if not value:
            raise ValueError("set but empty (or blank); unset it to use the SQLite file")
        scheme, sep, _ = value.partition("://")
        if not sep or scheme not in POSTGRES_SCHEMES:
            named = sep and re.fullmatch(r"[A-Za-z][A-Za-z0-9+.-]{0,15}", scheme)
            got = f"{scheme}://" if named else "an unknown scheme" if sep else "no scheme"
            raise ValueError(f"must be a postgresql:// or postgres:// URL, got {got}")
        import psycopg.conninfo

        try:
            psycopg.conninfo.conninfo_to_dict(value)
        except psycopg.Error:  # its message may quote the password: not passed on
            raise ValueError("not a URL libpq can parse (check its percent-escapes)") from None
        return value

    @field_validator("opcua_machines")
    @classmethod
    def _unique_machines(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(value)) != len(value):
            raise ValueError("machine names must be unique")
        return value

    @field_validator("opcua_private_key_path")
    @classmethod
    def _key_with_certificate(cls, value: Path | None, info: ValidationInfo) -> Path | None:
        if (value is None) != (info.data.get("opcua_certificate_path") is None):
            raise ValueError("set together with ROADHEADER_OPCUA_CERTIFICATE_PATH, or neither")
        return value

    @field_validator("opcua_with_http")
    @classmethod
    def _secure_or_allowed(cls, value: bool, info: ValidationInfo) -> bool:
        secure = info.data.get("opcua_private_key_path") is not None
        if value and not secure and not info.data.get("opcua_allow_insecure"):
            raise ValueError(
                "needs ROADHEADER_OPCUA_CERTIFICATE_PATH and _PRIVATE_KEY_PATH (Basic256Sha256), "
                "or ROADHEADER_OPCUA_ALLOW_INSECURE=true"
            )
        return value

    @field_validator("opcua_endpoint")
    @classmethod
    def _opc_tcp(cls, value: str) -> str:
        if not value.startswith("opc.tcp://"):
            raise ValueError("must be an opc.tcp:// URL, e.g. opc.tcp://0.0.0.0:4840/roadheader")
        return value

    @field_validator("dask_scheduler", mode="before")
    @classmethod
    def _blank_is_unset(cls, value: object) -> object:
        if isinstance(value, str):
            return value.strip() or None
        return value


def dask_scheduler_from_env(environ: Mapping[str, str] | None = None) -> str | None:
    """``ROADHEADER_DASK_SCHEDULER`` alone (blank: unset), the CLI's ``--scheduler`` default: a
    sweep does not read, nor fail on, the service's other settings."""
    env = os.environ if environ is None else environ
    return env.get("ROADHEADER_DASK_SCHEDULER", "").strip() or None


class SettingsError(ValueError):
    """The environment holds an invalid setting (the message is one line, naming it)."""


def load_settings() -> Settings:
    """Settings from the environment (``ROADHEADER_*``) and the defaults above.

    Raises SettingsError with a one-line message naming each invalid setting.
    """
    try:
        return Settings()
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            name = ".".join(str(p) for p in err["loc"])
            env = "ROADHEADER_" + str(err["loc"][0]).upper() if err["loc"] else "settings"
            problems.append(f"{env} ({name}): {err['msg'].removeprefix('Value error, ')}")
        raise SettingsError("invalid settings: " + "; ".join(problems)) from None
