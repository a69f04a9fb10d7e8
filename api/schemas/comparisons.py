"""Plan comparisons on the server: how a variant's overrides (``VariantModel.overrides`` of
``roadheader_client.models.comparisons``) merge onto the base request."""

from __future__ import annotations

from typing import Any

DIRECTIONS = ("heading_deg", "bearing_deg")
"""The two ways a pose gives its direction (``PoseModel``): exactly one of them."""


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` deep-merged onto ``base`` (dicts merge key by key, anything else replaces).

    >>> merge({"limits": {"max_steps": 15, "max_step_m": 0.8}}, {"limits": {"max_steps": 20}})
    {'limits': {'max_steps': 20, 'max_step_m': 0.8}}
    """
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def merge_request(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A variant's ``override`` merged onto the plan request ``base`` (``merge``), where one form
    of the roadway replaces the other: a variant's ``roadway.centre_line`` drops the base's
    ``point`` and ``heading_deg``, and a variant's ``point`` or ``heading_deg`` the base's
    ``centre_line`` (a variant that gives both gets the error a request with both gets); a
    variant's start ``bearing_deg`` or ``heading_deg`` replaces the base's direction likewise
    (a null one overrides nothing).

    >>> base = {"roadway": {"point": {"x_m": 2.0, "y_m": 0.0}, "heading_deg": 90.0}}
    >>> line = {"start": {"x_m": 0.0, "y_m": 0.0}, "heading_deg": 0.0, "elements": []}
    >>> merge_request(base, {"roadway": {"centre_line": line}})["roadway"] == {"centre_line": line}
    True
    >>> start = {"start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}}
    >>> merge_request(start, {"start": {"bearing_deg": 354.0, "heading_deg": None}})["start"]
    {'x_m': 0.8, 'y_m': 0.0, 'bearing_deg': 354.0}
    >>> merge_request(start, {"start": {"x_m": 1.0, "heading_deg": None}})["start"]
    {'x_m': 1.0, 'y_m': 0.0, 'heading_deg': 95.0}
    """
    out = merge(base, override)
    road, merged = override.get("roadway"), out.get("roadway")
    if isinstance(road, dict) and isinstance(merged, dict):
        merged = dict(merged)
        if road.get("centre_line") is not None:
            for key in ("point", "heading_deg"):
                if key not in road:
                    merged.pop(key, None)
        elif ("point" in road or "heading_deg" in road) and "centre_line" not in road:
            merged.pop("centre_line", None)
        out["roadway"] = merged
    start, merged = override.get("start"), out.get("start")
    if isinstance(start, dict) and isinstance(merged, dict):
        given = {k for k in DIRECTIONS if start.get(k) is not None}  # a null overrides nothing
        kept = given or {k for k in DIRECTIONS if base.get("start", {}).get(k) is not None}
        out["start"] = {k: v for k, v in merged.items() if k not in DIRECTIONS or k in kept}
        out["start"].update({k: base["start"][k] for k in kept - given})
    return out
