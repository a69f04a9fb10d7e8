"""A real PostgreSQL server for tests and benchmarks: ``initdb`` and ``pg_ctl`` in a temporary
directory, listening on a free port of 127.0.0.1 (its unix socket in that directory too).

The binaries are Debian's ``postgresql`` package (``/usr/lib/postgresql/<version>/bin``; found by
``pg_config --bindir``, else the newest of those directories, or ``ROADHEADER_PG_BINDIR``).
PostgreSQL refuses to run as root, so under root (the CI runs as root) the server runs as the
``postgres`` user the package creates (``nobody`` if there is none): the directory is made in
``/tmp`` and handed to that user, and every binary is started with its uid and gid.

The cluster authenticates TCP connections by password (SCRAM), so ``server.url()`` carries a
password, as a production URL does, and tests can check that it never shows. For tests it runs
with ``fsync=off``: they kill service processes, never the database host, and a committed
transaction survives a killed client either way (benchmarks pass ``fsync=True``).
"""

from __future__ import annotations

import glob
import os
import pwd
import secrets
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psycopg

START_ATTEMPTS = 3  # a port found free may be taken before the server binds it: try another
PG_TIMEOUT_S = 60  # pg_ctl's own bound on a start or stop (-t)


class PostgresMissing(RuntimeError):
    """initdb / pg_ctl are not installed."""


def find_bindir() -> Path | None:
    """The directory holding ``initdb`` and ``pg_ctl``, or None if PostgreSQL is not installed."""
    candidates: list[str] = []
    if env := os.environ.get("ROADHEADER_PG_BINDIR"):
        candidates.append(env)
    if shutil.which("pg_config"):
        out = subprocess.run(["pg_config", "--bindir"], capture_output=True, text=True)
        candidates.append(out.stdout.strip())

    def version(path: str) -> int:
        name = Path(path).parent.name
        return int(name) if name.isdigit() else 0

    candidates += sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=version, reverse=True)
    for c in candidates:
        if c and (Path(c) / "initdb").exists() and (Path(c) / "pg_ctl").exists():
            return Path(c)
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class PostgresServer:
    """A running server: connect with ``url()``; ``execute(statement)`` runs one."""

    bindir: Path
    directory: Path
    port: int
    password: str
    fsync: bool = False
    user: str = "postgres"

    def url(self, dbname: str = "postgres", **query: str) -> str:
        """A ``postgresql://`` URL of ``dbname`` on this server (with the password)."""
        tail = "&".join(f"{k}={v}" for k, v in query.items())
        return f"postgresql://{self.user}:{self.password}@127.0.0.1:{self.port}/{dbname}" + (
            f"?{tail}" if tail else ""
        )

    def stop(self) -> None:
        """Stop the server (fast shutdown: open connections are cut); ``start()`` restarts it."""
        _check(_pg(self.bindir, "pg_ctl", "-D", self.directory / "data", "-m", "fast", "-w",
                   "-t", PG_TIMEOUT_S, "stop"))  # fmt: skip

    def start(self) -> None:
        """Start the stopped server again, on the same port."""
        _check(_pg(self.bindir, "pg_ctl", "-D", self.directory / "data",
                   "-l", self.directory / "postgres.log", "-o", _options(self), "-w",
                   "-t", PG_TIMEOUT_S, "start"))  # fmt: skip

    def fresh_ledger_url(self) -> str:
        """The URL of a new, empty schema of database ``postgres`` (``search_path`` set to it in
        the URL), so that every test gets a ledger of its own on the one server."""
        name = "ledger_" + secrets.token_hex(6)
        self.execute(f"CREATE SCHEMA {name}")
        return self.url(options=f"-csearch_path%3D{name}")

    def execute(self, statement: str, params: tuple[object, ...] = ()) -> list[tuple[Any, ...]]:
        """Run one statement as the superuser (autocommit); its rows, if any. Over the unix
        socket, which trusts its local users: no password hashing per call."""
        socket_dir = str(self.directory)
        with psycopg.connect(
            host=socket_dir, port=self.port, user=self.user, dbname="postgres", autocommit=True
        ) as conn:
            cur = conn.execute(statement.encode(), params)
            return cur.fetchall() if cur.description is not None else []


def _owner() -> pwd.struct_passwd | None:
    """The user the server runs as when we are root (None: run as ourselves)."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        try:
            return pwd.getpwnam(name)
        except KeyError:
            continue
    raise PostgresMissing("running as root and neither a postgres nor a nobody user exists")


def _run_as() -> dict[str, object]:
    """``subprocess`` arguments that drop root to the server's owner (nothing otherwise)."""
    owner = _owner()
    if owner is None:
        return {}
    return {"user": owner.pw_uid, "group": owner.pw_gid, "extra_groups": []}


def _pg(bindir: Path, *args: str | Path | int) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [bindir / str(args[0]), *map(str, args[1:])],
        capture_output=True,
        text=True,
        timeout=PG_TIMEOUT_S + 10,
        stdin=subprocess.DEVNULL,
        **_run_as(),
    )


@contextmanager
def postgres_server(bindir: Path | None = None, *, fsync: bool = False) -> Iterator[PostgresServer]:
    """Initialise and start a cluster; stop it and remove its directory when the block ends.

    ``fsync`` True runs it as a production server would (every commit flushed to disk, as the
    SQLite ledger's ``synchronous=FULL`` does): what a benchmark comparing them needs.
    """
    bindir = bindir or find_bindir()
    if bindir is None:
        raise PostgresMissing(
            "PostgreSQL's initdb and pg_ctl were not found (pg_config --bindir, "
            "/usr/lib/postgresql/*/bin): install them with "
            "`apt-get install -y --no-install-recommends postgresql`"
        )
    owner = _owner()
    # under root in /tmp itself: a TMPDIR of root's own may not be open to the server's user
    directory = Path(tempfile.mkdtemp(prefix="roadheader-pg-", dir="/tmp" if owner else None))
    if owner is not None:
        os.chown(directory, owner.pw_uid, owner.pw_gid)
    data = directory / "data"
    password = secrets.token_hex(12)
    try:
        pwfile = directory / "pwfile"
        pwfile.write_text(password + "\n")
        if owner is not None:
            os.chown(pwfile, owner.pw_uid, owner.pw_gid)
        init = _pg(
            bindir, "initdb", "-D", data, "-U", "postgres", "--pwfile", pwfile,
            "--auth-local=trust", "--auth-host=scram-sha-256", "-E", "UTF8",
            "--locale=C", "-N", "--no-instructions",
        )  # fmt: skip
        if init.returncode != 0:
            raise RuntimeError(f"initdb failed: {init.stderr.strip()}")
        pwfile.unlink()
        server = _start(bindir, directory, data, password, fsync)
        try:
            yield server
        finally:
            _pg(bindir, "pg_ctl", "-D", data, "-m", "immediate", "-w", "-t", PG_TIMEOUT_S, "stop")
    finally:
        shutil.rmtree(directory, ignore_errors=True)


def _options(server: PostgresServer) -> str:
    """The server's command-line options (``pg_ctl -o``)."""
    return (
        f"-p {server.port} -k {server.directory} -c listen_addresses=127.0.0.1"
        " -c max_connections=60" + ("" if server.fsync else " -c fsync=off -c full_page_writes=off")
    )


def _check(done: subprocess.CompletedProcess[str]) -> None:
    if done.returncode != 0:
        raise RuntimeError(f"{done.args[0]} failed: {done.stderr.strip() or done.stdout.strip()}")


def _start(bindir: Path, directory: Path, data: Path, password: str, fsync: bool) -> PostgresServer:
    log = directory / "postgres.log"
    for _ in range(START_ATTEMPTS):
        server = PostgresServer(bindir, directory, _free_port(), password, fsync)
        started = _pg(
            bindir, "pg_ctl", "-D", data, "-l", log, "-o", _options(server), "-w",
            "-t", PG_TIMEOUT_S, "start",
        )  # fmt: skip
        if started.returncode == 0:
            return server
    tail = log.read_text()[-2000:] if log.exists() else started.stderr
    raise RuntimeError(f"PostgreSQL did not start on 127.0.0.1:\n{tail}")
