"""Structured logs: one JSON object per line, each carrying the request id of the request it serves."""

from __future__ import annotations

import contextvars
import json
import logging
import logging.config
import sys
import time
from typing import Any

request_id_var: contextvars.ContextVar[str | None] = contextvars.ContextVar("request_id", default=None)
trace_id_var: contextvars.ContextVar[str | None] = contextvars.ContextVar("trace_id", default=None)

# Attributes every LogRecord has; anything else was passed with ``extra=`` and is logged as a field.
# uvicorn's color_message repeats the message with ANSI colours: never wanted in JSON.
_STANDARD = set(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {"message", "asctime", "taskName",
                                                                              "color_message"}


class JsonFormatter(logging.Formatter):
    """``{"ts", "level", "logger", "message", "request_id", ...extra}`` on one line."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        request_id = request_id_var.get()
        if request_id:
            entry["request_id"] = request_id
        trace_id = trace_id_var.get()
        if trace_id:  # from the caller's traceparent header, so logs join the caller's trace
            entry["trace_id"] = trace_id
        for key, value in record.__dict__.items():
            if key not in _STANDARD and not key.startswith("_"):
                entry[key] = value
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str, ensure_ascii=False)


def configure_logging(level: str = "info") -> dict[str, Any]:
    """Route every logger to stderr as JSON (the app's and uvicorn's at ``level``); returns the dictConfig for uvicorn."""
    config: dict[str, Any] = {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {"json": {"()": JsonFormatter}},
        "handlers": {"stderr": {"class": "logging.StreamHandler", "formatter": "json", "stream": sys.stderr}},
        "loggers": {
            "app": {"handlers": ["stderr"], "level": level.upper(), "propagate": False},
            "huey": {"handlers": ["stderr"], "level": "WARNING", "propagate": False},  # its "Executing" lines
            "py.warnings": {"handlers": ["stderr"], "level": "WARNING", "propagate": False},  # numpy's, as JSON
            "uvicorn": {"handlers": ["stderr"], "level": level.upper(), "propagate": False},
            # The app writes its own access log (with route, status, duration and request id).
            "uvicorn.access": {"handlers": [], "level": "WARNING", "propagate": False},
            # Its warnings describe a client's malformed body, which the client is told of with a 400.
            "python_multipart": {"handlers": ["stderr"], "level": "ERROR", "propagate": False},
        },
        # Any other library's warnings: JSON lines too, not Python's bare last-resort output.
        "root": {"handlers": ["stderr"], "level": "WARNING"},
    }
    logging.config.dictConfig(config)
    logging.captureWarnings(True)  # warnings.warn (numpy, librosa) become log records, one JSON line each
    return config

