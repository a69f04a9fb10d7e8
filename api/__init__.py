"""The edge of roadheader-planner: the HTTP service, its wire schemas, the client and the CLI."""

from __future__ import annotations

from importlib import metadata

DISTRIBUTION = "roadheader-planner"


def package_version() -> str:
    """The installed distribution's version (``roadheader --version``, ``info.version`` of the
    OpenAPI document)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "0+unknown"
