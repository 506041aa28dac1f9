"""Progress of a replay on stderr (:class:`flutterwatch.commands._options.Progress`): a bar on a
terminal, a line every 15 s otherwise, nothing for replays shorter than 10 s.

The amount is the recorded log time passed, out of the file's log-time span (its chunk index);
a recovered file without an index shows no progress.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any, TextIO

from flutterwatch.service.progress import Progress


def with_progress(values: Iterable[Any], reader: Any, stream: TextIO) -> Iterator[Any]:
    """``values`` unchanged, reporting progress as they pass."""
    chunks = getattr(reader, "_chunks", None) or []
    if not chunks:
        yield from values
        return
    t0 = min(c.message_start_time for c in chunks)
    span = (max(c.message_end_time for c in chunks) - t0) * 1e-9
    p = Progress("replay", "s of recording", stream=stream, every_s=15.0, after_s=10.0)
    try:
        for r in values:
            p.update(round((r.log_time_ns - t0) * 1e-9), round(span))
            yield r
    finally:
        p.close()
