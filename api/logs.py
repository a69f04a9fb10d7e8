"""The service's logs: JSON lines on stderr, one object per record, with the request id.

``configure_logging`` points the ``api.*`` loggers and uvicorn's own at one handler (``create_app``
and ``serve`` call it); ``api.access`` logs every request (``api.middleware.RequestContext``).
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime
from typing import Any

from api.problems import REQUEST_ID

_STANDARD_ATTRS = set(vars(logging.makeLogRecord({}))) | {
    "message",
    "asctime",
    "taskName",
    "color_message",  # uvicorn's coloured copy of the message
}


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message, request id, and any extras."""

    def format(self, record: logging.LogRecord) -> str:
        data: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        request_id = REQUEST_ID.get()
        if request_id is not None:
            data["request_id"] = request_id
        for key, value in vars(record).items():
            if key not in _STANDARD_ATTRS and not key.startswith("_"):
                data[key] = value
        if record.exc_info:
            data["exception"] = self.formatException(record.exc_info)
        return json.dumps(data, default=str)


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time (test runners swap it)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _: Any) -> None:
        pass


def configure_logging(level: str) -> None:
    """JSON lines on stderr for ``api.*`` and uvicorn's own loggers (idempotent).

    uvicorn's handlers are replaced (its ``uvicorn.error`` propagates to ``uvicorn``), and its
    access log is switched off: ``api.access`` logs every request with its id and route.
    """
    handler = _StderrHandler()
    handler.setFormatter(JsonFormatter())
    for name in ("api", "uvicorn"):
        logger = logging.getLogger(name)
        logger.handlers = [handler]
        logger.propagate = False
        logger.setLevel(level)
    error = logging.getLogger("uvicorn.error")
    error.handlers = []
    error.propagate = True
    logging.getLogger("uvicorn.access").disabled = True
