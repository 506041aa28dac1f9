"""Foxglove-friendly topics in the session MCAP, beside the wire messages (docs/wire.md).

Written by :class:`flutterwatch.service.sinks.adapters.McapLogSink` (on by default)::

    <prefix>/<aircraft>/foxglove/waveforms  one message per sample: ``t_s`` and one double field per
                                         channel, named after it (``s5_h3.acc`` -> ``s5_h3_acc``);
                                         schema ``flutterwatch.foxglove.AccelSample<n>``, one per
                                         channel layout. Plot ``…/foxglove/waveforms.s5_h3_acc``.
    <prefix>/<aircraft>/foxglove/log     ``foxglove.Log``: every alarm raised (WARNING: caution and
                                         below, ERROR: warning), the go / no-go after each test
                                         point (INFO: go, WARNING: hold, ERROR: no-go), notes
    <prefix>/<aircraft>/foxglove/loci    the predicted loci, one message per speed at the session
                                         start: ``airspeed_eas_m_s``, ``mode{k}_frequency_hz``,
                                         ``mode{k}_damping_pct`` (plot with x = airspeed_eas_m_s)

The wire topics stay as they were (replay and recovery read only those). Schemas are protobuf
``FileDescriptorSet`` s; ``foxglove.Log`` is the ``foxglove-schemas-protobuf`` package's.
Sample messages are encoded with numpy (a double field is a varint tag and 8 little-endian
bytes), so a 512 Hz x 8 channel stream costs one ``add_message`` per sample and little else.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2

PACKAGE = "flutterwatch.foxglove"
LOG_LEVEL = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
ALARM_LOG_LEVEL = {"advisory": "INFO", "caution": "WARNING", "warning": "ERROR"}
DECISION_LOG_LEVEL = {"go": "INFO", "hold": "WARNING", "no-go": "ERROR"}


def field_name(channel: str) -> str:
    """A protobuf field name for a channel: ``s5_h3.acc`` -> ``s5_h3_acc`` (leading digit: ``c_``)."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", channel)
    return name if name and not name[0].isdigit() else f"c_{name}"


def flat_schema(message: str, fields: Sequence[str]) -> bytes:
    """A FileDescriptorSet of one proto3 message of double fields 1..n (``fields`` in order)."""
    fd = descriptor_pb2.FileDescriptorProto(
        name=f"{PACKAGE}.{message}.proto", package=PACKAGE, syntax="proto3"
    )
    msg = fd.message_type.add(name=message)
    for k, f in enumerate(fields, start=1):
        msg.field.add(
            name=f,
            number=k,
            type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
        )
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(fd)
    return fds.SerializeToString(deterministic=True)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def encode_rows(values: np.ndarray) -> list[bytes]:
    """Each row of ``values`` (n_rows, n_fields) as a message of double fields 1..n_fields.

    proto3 wire format: the tag varint ``(number << 3) | 1`` (fixed64), then the little-endian
    double. All fields are written (0.0 included), so every message has the same length.
    """
    v = np.ascontiguousarray(values, dtype="<f8")
    n, m = v.shape
    tags = [_varint(((k + 1) << 3) | 1) for k in range(m)]
    dt = np.dtype(
        [item for k in range(m) for item in ((f"t{k}", f"S{len(tags[k])}"), (f"v{k}", "<f8"))]
    )
    rec = np.empty(n, dt)
    for k in range(m):
        rec[f"t{k}"] = tags[k]
        rec[f"v{k}"] = v[:, k]
    raw = rec.tobytes()
    size = dt.itemsize
    return [raw[i * size : (i + 1) * size] for i in range(n)]


def log_schema() -> tuple[str, bytes]:
    """``foxglove.Log`` and its FileDescriptorSet (with its Timestamp dependency)."""
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from google.protobuf import timestamp_pb2

    fds = descriptor_pb2.FileDescriptorSet()
    for f in (timestamp_pb2.DESCRIPTOR, Log.DESCRIPTOR.file):
        proto = descriptor_pb2.FileDescriptorProto()
        f.CopyToProto(proto)
        fds.file.append(proto)
    return Log.DESCRIPTOR.full_name, fds.SerializeToString(deterministic=True)


def encode_log(time_ns: int, level: str, message: str, name: str) -> bytes:
    from foxglove_schemas_protobuf.Log_pb2 import Log

    log = Log(level=LOG_LEVEL.get(level, 0), message=message, name=name)
    log.timestamp.seconds, log.timestamp.nanos = divmod(int(time_ns), 10**9)
    return log.SerializeToString()


class FoxgloveTopics:
    """Write the Foxglove topics through ``write(topic, schema_name, schema_data, data, log_ns,
    publish_ns)`` (:meth:`flutterwatch.service.recording.writer.SessionWriter.write_other`).

    ``log_time`` is a function (data time [ns] -> log time [ns]): the log sink's "data"
    convention. With ``receive_ns`` given (the "receive" convention) a message is logged at that
    time instead (a block's samples at its receive time plus their offset in the block).
    """

    def __init__(
        self, write: Callable[..., None], base: str, log_time: Callable[[int], int]
    ) -> None:
        self._write, self.base, self._log_time = write, base.rstrip("/"), log_time
        self._layouts: dict[tuple[str, ...], tuple[str, bytes]] = {}
        self._log = log_schema()

    def _at(self, data_ns: int, receive_ns: int | None) -> int:
        return self._log_time(data_ns) if receive_ns is None else max(int(receive_ns), 0)

    def accel(self, block: Any, receive_ns: int | None = None) -> None:
        """Every sample of a :class:`flutterwatch.service.wire.AccelBlock` as one message, at its own time."""
        layout = self._layouts.get(block.channels)
        if layout is None:
            names = ["t_s", *(field_name(c) for c in block.channels)]
            if len(set(names)) != len(names):
                return  # channel names that collide as field names: not written
            layout = (
                f"{PACKAGE}.AccelSample{len(self._layouts) + 1}",
                flat_schema(f"AccelSample{len(self._layouts) + 1}", names),
            )
            self._layouts[block.channels] = layout
        t = np.asarray(block.times_ns(), np.int64)
        x = np.asarray(block.samples, np.float64)
        rows = encode_rows(np.column_stack([t * 1e-9, x]))
        schema, data = layout
        t0 = int(t[0]) if t.size else 0
        for tk, row in zip(t.tolist(), rows):
            at = self._at(tk, None if receive_ns is None else receive_ns + tk - t0)
            self._write(f"{self.base}/waveforms", schema, data, row, at, tk)

    def log(
        self, time_ns: int, level: str, message: str, name: str, receive_ns: int | None = None
    ) -> None:
        schema, data = self._log
        self._write(
            f"{self.base}/log",
            schema,
            data,
            encode_log(time_ns, level, message, name),
            self._at(time_ns, receive_ns),
            int(time_ns),
        )

    def loci(self, loci: Any, time_ns: int, receive_ns: int | None = None) -> None:
        """The predicted loci at ``time_ns``: one message per speed, EAS [m/s], f [Hz], ζ [%]."""
        fields = ["airspeed_eas_m_s"]
        cols = [np.asarray(loci.speeds, float) * float(loci.speed_m_s)]
        for m in loci.modes:
            fields += [f"mode{m.mode}_frequency_hz", f"mode{m.mode}_damping_pct"]
            cols += [
                np.asarray(m.frequency_rad_s, float) / (2 * math.pi),
                100.0 * np.asarray(m.damping_ratio, float),
            ]
        schema = f"{PACKAGE}.PredictedLoci"
        data = flat_schema("PredictedLoci", fields)
        for row in encode_rows(np.column_stack(cols)):  # a lost mode (NaN) stays NaN
            self._write(
                f"{self.base}/loci",
                schema,
                data,
                row,
                self._at(int(time_ns), receive_ns),
                int(time_ns),
            )
