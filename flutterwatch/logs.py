"""Logging for the commands and the service: the standard :mod:`logging` module, configured once.

Every module logs through ``logging.getLogger(__name__)`` (the service's lifecycle, warnings,
what it skipped); the console report (test points, estimates, alarms, go/no-go: the
``ConsoleSink``) and a command's result tables stay plain output on stdout. :func:`configure`
is called by the command line with ``--log-level`` and ``--log-format``:

* ``text`` (default): one line per event on stderr, ``flutterwatch COMMAND: [warning: ]message``;
* ``json``: one JSON object per line (``time``, ``level``, ``command``, ``logger``, ``message``
  and any ``extra`` fields) for containers and log collectors (the compose file sets it).

The environment variables ``FLUTTERWATCH_LOG_LEVEL`` and ``FLUTTERWATCH_LOG_FORMAT`` give the
defaults.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import sys
from typing import Any, TextIO

FORMATS = ("text", "json")
LEVELS = ("debug", "info", "warning", "error")
_STANDARD = set(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {"message", "asctime"}


class TextFormatter(logging.Formatter):
    """``flutterwatch COMMAND: message``; warnings and errors say so after the command."""

    def __init__(self, command: str) -> None:
        super().__init__()
        self.command = command

    def format(self, record: logging.LogRecord) -> str:
        tag = {
            logging.WARNING: "warning: ",
            logging.ERROR: "error: ",
            logging.CRITICAL: "error: ",
        }.get(record.levelno, "")
        text = (
            " ".join(record.getMessage().split())
            if record.levelno >= logging.WARNING
            else record.getMessage()
        )
        return f"flutterwatch {self.command}: {tag}{text}"


class JsonFormatter(logging.Formatter):
    """One JSON object per event, with the record's ``extra`` fields."""

    def __init__(self, command: str) -> None:
        super().__init__()
        self.command = command

    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "time": dt.datetime.fromtimestamp(record.created, dt.UTC).isoformat(
                timespec="milliseconds"
            ),
            "level": record.levelname.lower(),
            "command": self.command,
            "logger": record.name,
            "message": record.getMessage(),
        }
        for k, v in record.__dict__.items():
            if k not in _STANDARD and not k.startswith("_"):
                doc[k] = v
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc, default=str)


def configure(
    command: str, level: str | None = None, fmt: str | None = None, stream: TextIO | None = None
) -> logging.Logger:
    """Send the ``flutterwatch`` loggers to ``stream`` (stderr) at ``level`` in ``fmt``."""
    level = (level or os.environ.get("FLUTTERWATCH_LOG_LEVEL") or "info").lower()
    fmt = (fmt or os.environ.get("FLUTTERWATCH_LOG_FORMAT") or "text").lower()
    if level not in LEVELS:
        level = "info"
    if fmt not in FORMATS:
        fmt = "text"
    root = logging.getLogger("flutterwatch")
    for h in list(root.handlers):
        root.removeHandler(h)
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(TextFormatter(command) if fmt == "text" else JsonFormatter(command))
    root.addHandler(handler)
    root.setLevel(level.upper())
    root.propagate = False
    return root
