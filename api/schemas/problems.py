"""Wire models of problem details (RFC 9457) and the health endpoints: the client's
(``roadheader_client.models.problems``), which need no conversion."""

from __future__ import annotations

from roadheader_client.models.problems import (
    FieldErrorOut,
    LivezOut,
    PoolOut,
    ProblemOut,
    ReadyzOut,
    RelaxationOut,
)

__all__ = ["FieldErrorOut", "LivezOut", "PoolOut", "ProblemOut", "ReadyzOut", "RelaxationOut"]
