"""A typed Python client of the roadheader planner's v1 HTTP service, on httpx and pydantic alone.

    >>> from roadheader_client import RoadheaderClient
    >>> from roadheader_client.models import PlanRequestModel, PoseModel
    >>> request = PlanRequestModel(start=PoseModel(x_m=0.8, y_m=0.0, heading_deg=95.0))
    >>> with RoadheaderClient("http://127.0.0.1:8000") as client:  # doctest: +SKIP
    ...     client.plan(request).metrics.derived_area_m2
    2.47...

``RoadheaderClient`` (blocking) and ``AsyncRoadheaderClient`` (``await``ed) have a method per
operation of the contract (``roadheader_client.client``); ``roadheader_client.models`` holds the
request and answer models, the same ones the service validates and serialises with. A problem
answer raises ``ProblemError``. Install it alone with ``pip install ./client`` from a checkout
(docs/api.md, "The Python client"); the service's distribution ships it too.
"""

from __future__ import annotations

from roadheader_client.client import (
    DEFAULT_TIMEOUT_S,
    AsyncRoadheaderClient,
    ProblemError,
    RoadheaderClient,
)

__all__ = ["DEFAULT_TIMEOUT_S", "AsyncRoadheaderClient", "ProblemError", "RoadheaderClient"]
