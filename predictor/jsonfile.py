"""Reading a JSON input file (model, loci, schedule, configuration) with one-line errors.

Every way a file can fail to be JSON data is one error of the caller's class naming the file:
unreadable, not UTF-8 text, not JSON, nested too deeply (Python's parser recurses), too large.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flutterwatch.predictor.errors import FlutterWatchError

MAX_BYTES = 512 * 1024 * 1024  # an input file larger than this is refused before parsing


def read_json(path: str | Path, what: str, error: type[FlutterWatchError]) -> Any:
    """Parse ``path`` as JSON; any failure is ``error`` with the file and ``what`` it is.

    Parameters
    ----------
    path : the file
    what : what it should be, for the message (e.g. ``"model file"``)
    error : the error class to raise (e.g. ``ModelError``, ``ConfigError``)
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise error(f"{p}: {what} of {size} bytes is too large (limit {MAX_BYTES})")
        data = p.read_bytes()
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror})") from None
    return parse_json(data, f"{p}: {what}", error)


def parse_json(data: bytes | str, where: str, error: type[FlutterWatchError]) -> Any:
    """``data`` (UTF-8 bytes or text) as JSON; every failure is ``error``."""
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise error(
                f"{where} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
            ) from None
    else:
        text = data
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(
            f"{where} is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    except RecursionError:  # e.g. 100 000 nested brackets
        raise error(f"{where} is nested too deeply to be a FlutterWatch file") from None
