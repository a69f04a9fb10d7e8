"""The typed Python client of the v1 service: ``roadheader_client.client``'s, under the name
callers of the service's distribution have used (``from api.client import RoadheaderClient``).

The client lives in the ``roadheader-client`` distribution (``client/``), which needs httpx and
pydantic alone; import it from ``roadheader_client`` in new code.
"""

from __future__ import annotations

from roadheader_client.client import (
    DEFAULT_TIMEOUT_S,
    AsyncRoadheaderClient,
    ProblemError,
    RoadheaderClient,
)

__all__ = ["DEFAULT_TIMEOUT_S", "AsyncRoadheaderClient", "ProblemError", "RoadheaderClient"]
