"""``roadheader serve``: the HTTP service under uvicorn (settings from ``ROADHEADER_*``).

What stops the start is one line on stderr and exit code 2, before any worker starts: an
invalid setting (naming its variable), a database file that cannot be opened, a port that is in
use (or an address that cannot be bound). The port is bound here, before the service is built,
and handed to uvicorn, so no other process can take it in between.
"""

from __future__ import annotations

import argparse
import errno
import socket

from api.cli.common import EXIT_FAILED, EXIT_INVALID, EXIT_OK, CliError, exit_codes

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000


def listen_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``host:port`` as uvicorn binds one (SO_REUSEADDR, IPv6 for an
    address with ':'); an address that cannot be bound is CliError naming the option."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        reason = exc.strerror or str(exc)
        in_use = exc.errno == errno.EADDRINUSE
        hint = "; another server is using it: pick another --port" if in_use else ""
        raise CliError(f"--host/--port: cannot listen on {host}:{port}: {reason}{hint}") from exc
    return sock


def cmd_serve(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise CliError(f"--port: must be in 1..65535, got {args.port}")
    from api.main import StartupFailed, serve  # the web stack loads only for this command
    from api.settings import SettingsError, load_settings
    from api.store import StoreUnavailable

    try:
        settings = load_settings()
    except SettingsError as exc:
        raise CliError(str(exc)) from exc
    sock = listen_socket(args.host, args.port)
    try:
        serve(args.host, args.port, settings=settings, sock=sock)
    except StoreUnavailable as exc:  # the message never holds a database URL's password
        setting = "URL" if settings.database_url is not None else "PATH"
        one_line = " ".join(str(exc).split())  # libpq's messages run over several lines
        raise CliError(f"ROADHEADER_DATABASE_{setting}: {one_line}") from exc
    except StartupFailed as exc:
        raise CliError(str(exc), EXIT_FAILED) from exc
    finally:
        sock.close()
    return EXIT_OK


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``roadheader serve`` and its options."""
    sv = sub.add_parser(
        "serve",
        help="run the HTTP service (settings from ROADHEADER_* environment variables)",
        description="Run the HTTP planning service under uvicorn; docs/api.md lists the settings. "
        "An invalid setting, a database that cannot be opened or a port in use is one line on "
        "stderr and exit code 2.",
        epilog=exit_codes(EXIT_OK, EXIT_FAILED, EXIT_INVALID),
    )
    sv.add_argument(
        "--host",
        default=DEFAULT_HOST,
        metavar="ADDRESS",
        help="interface address to listen on (0.0.0.0: every interface)",
    )
    sv.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help="TCP port to listen on [1..65535]"
    )
    sv.set_defaults(func=cmd_serve)
