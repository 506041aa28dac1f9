"""Rewrite a damaged session file as a finished, indexed one."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from mcap.writer import CompressionType, Writer

from flutterwatch.service.errors import RecordingError
from flutterwatch.service.recording.reader import ReadReport, RecordingWarning, SessionReader
from flutterwatch.service.recording.writer import LIBRARY


def recover(src: str | Path, dst: str | Path, *, chunk_size: int = 1 << 20) -> ReadReport:
    """Copy every readable record of ``src`` into a new, finished, indexed ``dst``.

    Schemas, channels, metadata, attachments and messages (in file order, the order the monitor
    received them, which replay follows; with their log and publish times and sequence numbers)
    are kept; what could not be read is in the returned
    report (also readable from a :class:`~flutterwatch.service.recording.reader.SessionReader` of ``src``).

    Raises
    ------
    RecordingError
        If ``src`` is not an MCAP file, holds no readable record at all, or ``dst`` is ``src``.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists() and os.path.samefile(src, dst):
        raise RecordingError(f"recover would overwrite its input {src}; choose another output")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)  # the report says it all
        reader = SessionReader(src)
    if not (
        reader.report.messages
        or reader.schemas
        or reader.channels
        or reader.metadata
        or reader.attachments
    ):
        raise RecordingError(
            f"{src}: nothing to recover, no readable record in its {reader.report.file_bytes} bytes"
        )
    tmp = dst.with_name(dst.name + ".partial")
    with open(tmp, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="", library=LIBRARY)
        schema_ids = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in reader.schemas.items()
        }
        channel_ids = {
            cid: w.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for cid, c in reader.channels.items()
        }
        by_topic = {c.topic: channel_ids[cid] for cid, c in reader.channels.items()}
        for name, data in reader.metadata.items():
            w.add_metadata(name, data)
        for a in reader.attachments:
            w.add_attachment(a.log_time_ns, a.log_time_ns, a.name, a.media_type, a.data)
        for m in reader.messages(order="file"):
            w.add_message(
                by_topic[m.topic],
                log_time=m.log_time_ns,
                data=m.data,
                publish_time=m.publish_time_ns,
                sequence=m.sequence,
            )
        w.finish()
    os.replace(tmp, dst)
    return reader.report
