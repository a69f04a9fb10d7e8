"""``roadheader serve``: the HTTP service under uvicorn (settings from ``ROADHEADER_*``)."""

from __future__ import annotations

import argparse

from api.cli.common import CliError


def cmd_serve(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise CliError(f"--port: must be in 1..65535, got {args.port}")
    from api.main import serve  # the web stack loads only for this command
    from api.settings import SettingsError

    try:
        serve(args.host, args.port)
    except SettingsError as exc:
        raise CliError(str(exc)) from exc
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``roadheader serve`` and its options."""
    sv = sub.add_parser(
        "serve",
        help="run the HTTP service (settings from ROADHEADER_* environment variables)",
        description="Run the HTTP planning service under uvicorn; docs/api.md lists the settings.",
    )
    sv.add_argument("--host", default="127.0.0.1", help="interface to listen on")
    sv.add_argument("--port", type=int, default=8000, help="TCP port")
    sv.set_defaults(func=cmd_serve)
