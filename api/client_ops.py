"""The v1 contract's operations as the Python client sends them: ``roadheader_client.ops``'s,
under their earlier name."""

from __future__ import annotations

from roadheader_client.ops import Op, Ops, request_body

__all__ = ["Op", "Ops", "request_body"]
