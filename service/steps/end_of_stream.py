"""End of stream by sequence number, not by arrival.

A finished source publishes one status message on the aircraft's ``status`` key whose JSON
payload has ``"end_of_stream": true`` and names, per stream it published, the run and the last
sequence number it sent::

    {"end_of_stream": true, "run_id": "...",
     "streams": {"accel": {"run_id": "...", "last_seq": 5519},
                 "flight": {"run_id": "...", "last_seq": 812}}}

(``last_seq`` -1: the stream sent nothing). The status travels on another key than the data, so
it may arrive before the last values it names: the pipeline ends a stream only once the value
with that run and sequence number has arrived (everything before it has then arrived or is known
lost, a gap in the sequence numbers), whatever order the messages arrived or were logged in.

Sessions recorded before the ``streams`` table existed carry the counts ``accel_blocks`` and
``flight_states`` with the run id: they give the same last sequence numbers (``count - 1``). A
notice with neither names no sequence; it ends every stream where it arrives (counted as
``unsequenced``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from flutterwatch.service import wire

_LEGACY_COUNTS = {"accel": "accel_blocks", "flight": "flight_states"}


@dataclass(frozen=True, slots=True)
class StreamEnd:
    """The last value of one stream: its run and sequence number (-1: none was sent)."""

    run_id: str
    last_seq: int


def is_end_of_stream(value: wire.WireValue) -> bool:
    """Whether a value is a source's end-of-stream notice: a StatusMsg whose payload has
    ``"end_of_stream": true`` (published on the aircraft's ``status`` key by a finished source)."""
    return isinstance(value, wire.StatusMsg) and value.payload().get("end_of_stream") is True


def stream_ends(value: wire.StatusMsg) -> dict[str, StreamEnd] | None:
    """The streams an end-of-stream notice ends, with their last values; None when it names no
    sequence numbers (an unsequenced notice). Entries that are not well formed are left out."""
    p = value.payload()
    table = p.get("streams")
    out: dict[str, StreamEnd] = {}
    if isinstance(table, Mapping):
        for stream, entry in table.items():
            if stream in wire.STREAMS and isinstance(entry, Mapping):
                end = _end(entry.get("run_id"), entry.get("last_seq"))
                if end is not None:
                    out[str(stream)] = end
        return out
    run = p.get("run_id", value.run_id)
    for stream, key in _LEGACY_COUNTS.items():
        n = p.get(key)
        if isinstance(n, int) and not isinstance(n, bool):
            end = _end(run, n - 1)
            if end is not None:
                out[stream] = end
    return out or None


def _end(run_id: Any, last_seq: Any) -> StreamEnd | None:
    if not (isinstance(run_id, str) and run_id):
        return None
    if isinstance(last_seq, bool) or not isinstance(last_seq, int) or last_seq < -1:
        return None
    return StreamEnd(run_id, last_seq)


def end_of_stream_payload(ends: Mapping[str, StreamEnd], **extra: Any) -> str:
    """The JSON payload of an end-of-stream notice naming ``ends`` (plus ``extra`` fields)."""
    body = {
        "end_of_stream": True,
        **extra,
        "streams": {s: {"run_id": e.run_id, "last_seq": e.last_seq} for s, e in ends.items()},
    }
    return json.dumps(body)
