"""``roadheader opcua``: the tracking sessions over OPC UA, without HTTP (settings from
``ROADHEADER_*``; docs/deployment.md, "OPC UA for machine control systems")."""

from __future__ import annotations

import argparse
import asyncio

from pydantic import ValidationError

from api.cli.common import EXIT_INVALID, EXIT_OK, CliError, exit_codes


def cmd_opcua(args: argparse.Namespace) -> int:
    from api.settings import SettingsError, load_settings

    try:
        settings = load_settings()
        if args.endpoint is not None:
            settings = settings.model_validate(
                {**settings.model_dump(), "opcua_endpoint": args.endpoint}
            )
        from api.logs import configure_logging
        from api.opcua.run import serve_opcua  # asyncua loads only for this command
        from api.opcua.server import ListenFailed

        configure_logging(settings.log_level)
        try:
            asyncio.run(serve_opcua(settings))
        except ListenFailed as exc:
            raise CliError(f"--endpoint (ROADHEADER_OPCUA_ENDPOINT): {exc}") from exc
    except SettingsError as exc:
        raise CliError(str(exc)) from exc
    except ValidationError as exc:  # --endpoint refused by the settings' check
        raise CliError(f"--endpoint: {exc.errors()[0]['msg']}") from exc
    return EXIT_OK


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``roadheader opcua`` and its options."""
    p = sub.add_parser(
        "opcua",
        help="serve the tracking sessions over OPC UA (settings from ROADHEADER_*)",
        description=(
            "Run the OPC UA server for machine control systems: one object per machine "
            "(ROADHEADER_OPCUA_MACHINES) under Objects/Roadheaders, over the same session "
            "ledger and workers as the HTTP service. Basic256Sha256 needs "
            "ROADHEADER_OPCUA_CERTIFICATE_PATH and ROADHEADER_OPCUA_PRIVATE_KEY_PATH; "
            "ROADHEADER_OPCUA_ALLOW_INSECURE=true also serves policy None. "
            "docs/deployment.md has the address space. An invalid setting is one line on "
            "stderr and exit code 2, before anything starts."
        ),
        epilog=exit_codes(EXIT_OK, EXIT_INVALID),
    )
    p.add_argument(
        "--endpoint",
        default=None,
        metavar="URL",
        help="opc.tcp:// URL to listen on (default: ROADHEADER_OPCUA_ENDPOINT, itself "
        "opc.tcp://127.0.0.1:4840/roadheader)",
    )
    p.set_defaults(func=cmd_opcua)
