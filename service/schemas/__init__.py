"""The FlutterWatch wire schemas (protobuf), built programmatically.

The schema set is declared once, in :data:`FILE` below, as plain Python values. From that one
declaration this module builds

* the ``FileDescriptorProto`` that the protobuf runtime uses to encode and decode messages,
* the serialized ``FileDescriptorSet`` written as MCAP schema data (encoding ``"protobuf"``), so
  that Foxglove and rerun decode recorded sessions, and
* the text of ``flutterwatch_v1.proto`` (committed beside this file, checked by a test), for readers
  and for other languages' code generators.

Why not ``protoc``-generated ``*_pb2.py``: ``protoc`` is not installable here except through
``grpcio-tools`` (a second, 6 MB native dependency), and generated code pins a protobuf runtime
range (``ValidateProtobufRuntimeVersion``) that would couple this project's protobuf version to the
generator's. Building the descriptor directly has neither cost and keeps one source of truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message

PACKAGE = "flutterwatch.v1"
FILE_NAME = "flutterwatch_v1.proto"
PROTO_PATH = Path(__file__).with_name(FILE_NAME)
SCHEMA_VERSION = 1


@dataclass(frozen=True, slots=True)
class Field:
    """One message field: ``type`` is a scalar name or the name of a message/enum of this file."""

    name: str
    number: int
    type: str
    doc: str
    label: str = ""  # "", "repeated" or "optional"


@dataclass(frozen=True, slots=True)
class Enum:
    name: str
    doc: str
    values: tuple[tuple[str, int, str], ...]


@dataclass(frozen=True, slots=True)
class MessageDef:
    name: str
    doc: str
    fields: tuple[Field, ...]


_VERSION = Field("schema_version", 1, "uint32", "Schema version of this message; 1 for this file.")
_RUN = Field(
    "run_id", 2, "string", "Identifier of the publisher run; new at every publisher start."
)
_SEQ = Field("seq", 3, "uint64", "Sequence number within the run and stream, consecutive from 0.")
_TIME = Field("time_ns", 4, "int64", "Time of the value [ns].")

DEFS: tuple[Enum | MessageDef, ...] = (
    Enum(
        "WindowKind",
        "Which data an estimate was identified from.",
        (
            ("WINDOW_KIND_UNSPECIFIED", 0, "Invalid; never sent."),
            ("WINDOW_KIND_TEST_POINT", 1, "A whole steady test point."),
            ("WINDOW_KIND_SLIDING", 2, "A sliding window of continuous monitoring."),
        ),
    ),
    Enum(
        "AlarmLevel",
        "Crew-alerting levels, in increasing severity.",
        (
            ("ALARM_LEVEL_UNSPECIFIED", 0, "Invalid; never sent."),
            ("ALARM_LEVEL_ADVISORY", 1, "Awareness; no action needed."),
            ("ALARM_LEVEL_CAUTION", 2, "Attention; prepare to stop the test."),
            ("ALARM_LEVEL_WARNING", 3, "Stop the test; return to a safe speed."),
        ),
    ),
    MessageDef(
        "AccelBlock",
        "A block of accelerometer samples from all channels; one message per block.",
        (
            _VERSION,
            _RUN,
            _SEQ,
            Field("t0_ns", 4, "int64", "Time of the first sample [ns]; sample i is at t0 + i/fs."),
            Field("fs_hz", 5, "double", "Sample rate [Hz]."),
            Field("channels", 6, "string", "Channel names, one per column.", "repeated"),
            Field("units", 7, "string", 'Unit of each channel, e.g. "m/s^2".', "repeated"),
            Field("n_samples", 8, "uint32", "Number of samples (rows) in the block."),
            Field(
                "samples_f32le",
                9,
                "bytes",
                "Samples as little-endian float32, row-major (n_samples, n_channels).",
            ),
            Field(
                "input_channels",
                10,
                "string",
                "Exciter input channel names (force or command), sampled with the "
                "accelerations; empty when no input is measured.",
                "repeated",
            ),
            Field("input_units", 11, "string", 'Unit of each input channel, e.g. "N".', "repeated"),
            Field(
                "input_points",
                12,
                "string",
                "Control point each input acts on (a model label).",
                "repeated",
            ),
            Field(
                "input_kinds", 13, "string", 'Kind of each input: "force" or "command".', "repeated"
            ),
            Field(
                "input_samples_f32le",
                14,
                "bytes",
                "Input samples as little-endian float32, row-major (n_samples, n_inputs).",
            ),
        ),
    ),
    MessageDef(
        "FlightState",
        "Air data and test-point identity at one instant.",
        (
            _VERSION,
            _RUN,
            _SEQ,
            _TIME,
            Field("airspeed_true_m_s", 5, "double", "True airspeed [m/s]."),
            Field("airspeed_eas_m_s", 6, "double", "Equivalent airspeed [m/s]."),
            Field("density_kg_m3", 7, "double", "Air density [kg/m^3]."),
            Field("mach", 8, "double", "Mach number [-]."),
            Field("altitude_m", 9, "double", "Pressure altitude [m]."),
            Field("test_point_id", 10, "string", "Current test point; empty between points."),
        ),
    ),
    MessageDef(
        "Mode",
        "One identified mode.",
        (
            Field("frequency_hz", 1, "double", "Damped natural frequency [Hz]."),
            Field("frequency_hz_std", 2, "double", "Standard deviation of frequency_hz [Hz]."),
            Field("damping_ratio", 3, "double", "Damping ratio zeta = -Re(lambda)/|lambda| [-]."),
            Field("damping_ratio_std", 4, "double", "Standard deviation of damping_ratio [-]."),
            Field("predicted_mode", 5, "uint32", "Matched predicted mode number; 0 = none."),
            Field("mac", 6, "double", "MAC with the matched predicted shape [-].", "optional"),
            Field("quality", 7, "string", "Data-quality flags; empty when clean.", "repeated"),
            Field(
                "method",
                8,
                "string",
                'Estimator: "ssi-cov" (output-only), "io-lscf" (input-output), "era" (free '
                "decay); empty in older sessions (output-only).",
            ),
        ),
    ),
    MessageDef(
        "Estimate",
        "One identified set of modes for a test point or a sliding window.",
        (
            _VERSION,
            _RUN,
            _SEQ,
            _TIME,
            Field("test_point_id", 5, "string", "Test point of the data; empty for none."),
            Field("airspeed_eas_m_s", 6, "double", "Mean equivalent airspeed of the data [m/s]."),
            Field("window", 7, "WindowKind", "Test point or sliding window."),
            Field("window_start_ns", 8, "int64", "Time of the first sample used [ns]."),
            Field("window_end_ns", 9, "int64", "Time just after the last sample used [ns]."),
            Field("modes", 10, "Mode", "Identified modes.", "repeated"),
            Field("quality", 11, "string", "Data-quality flags of the window.", "repeated"),
        ),
    ),
    MessageDef(
        "Alarm",
        "A flutter alarm with its evidence.",
        (
            _VERSION,
            _RUN,
            _SEQ,
            _TIME,
            Field("level", 5, "AlarmLevel", "Severity."),
            Field("kind", 6, "string", 'Alarm rule, e.g. "damping_threshold", "trend".'),
            Field("mode", 7, "uint32", "Predicted mode number concerned; 0 = none."),
            Field("airspeed_eas_m_s", 8, "double", "Equivalent airspeed when it fired [m/s]."),
            Field("message", 9, "string", "One line for the test engineer."),
            Field("evidence_json", 10, "string", "Evidence as a JSON object."),
            Field("quality", 11, "string", "Data-quality flags.", "repeated"),
        ),
    ),
    MessageDef(
        "Status",
        "Service health and current state as a JSON object.",
        (_VERSION, _RUN, _SEQ, _TIME, Field("payload_json", 5, "string", "JSON object.")),
    ),
)

MESSAGE_NAMES: tuple[str, ...] = tuple(d.name for d in DEFS if isinstance(d, MessageDef))

_FDP = descriptor_pb2.FieldDescriptorProto
_SCALARS = {
    "double": _FDP.TYPE_DOUBLE,
    "float": _FDP.TYPE_FLOAT,
    "int64": _FDP.TYPE_INT64,
    "uint64": _FDP.TYPE_UINT64,
    "int32": _FDP.TYPE_INT32,
    "uint32": _FDP.TYPE_UINT32,
    "bool": _FDP.TYPE_BOOL,
    "string": _FDP.TYPE_STRING,
    "bytes": _FDP.TYPE_BYTES,
}


def file_descriptor_proto() -> descriptor_pb2.FileDescriptorProto:
    """The ``FileDescriptorProto`` of :data:`DEFS` (a fresh copy)."""
    fdp = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    kinds = {d.name: isinstance(d, Enum) for d in DEFS}
    for d in DEFS:
        if isinstance(d, Enum):
            e = fdp.enum_type.add(name=d.name)
            for vname, number, _ in d.values:
                e.value.add(name=vname, number=number)
            continue
        m = fdp.message_type.add(name=d.name)
        for f in d.fields:
            fp = m.field.add(name=f.name, number=f.number, json_name=_json_name(f.name))
            fp.label = _FDP.LABEL_REPEATED if f.label == "repeated" else _FDP.LABEL_OPTIONAL
            if f.type in _SCALARS:
                fp.type = _SCALARS[f.type]
            else:
                fp.type = _FDP.TYPE_ENUM if kinds[f.type] else _FDP.TYPE_MESSAGE
                fp.type_name = f".{PACKAGE}.{f.type}"
            if f.label == "optional":  # proto3 explicit presence: a synthetic one-field oneof
                fp.proto3_optional = True
                fp.oneof_index = len(m.oneof_decl)
                m.oneof_decl.add(name=f"_{f.name}")
    return fdp


def _json_name(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(p[:1].upper() + p[1:] for p in rest)


@cache
def _pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()  # private pool: no clash with other users' protos
    pool.Add(file_descriptor_proto())
    return pool


@cache
def message_class(name: str) -> type[Message]:
    """The protobuf message class of ``name`` (e.g. ``"AccelBlock"``)."""
    return message_factory.GetMessageClass(_pool().FindMessageTypeByName(f"{PACKAGE}.{name}"))


@cache
def enum_values(name: str) -> dict[str, int]:
    """Name -> number of the enum ``name`` (e.g. ``"WindowKind"``)."""
    e = _pool().FindEnumTypeByName(f"{PACKAGE}.{name}")
    return {v.name: v.number for v in e.values}


def full_name(name: str) -> str:
    """Fully qualified schema name, e.g. ``"flutterwatch.v1.AccelBlock"`` (the MCAP schema name)."""
    return f"{PACKAGE}.{name}"


@cache
def file_descriptor_set() -> bytes:
    """The serialized ``FileDescriptorSet`` (MCAP schema data for every message of this file)."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(file_descriptor_proto())
    return fds.SerializeToString(deterministic=True)


def render_proto() -> str:
    """The ``.proto`` text of :data:`DEFS` (what ``flutterwatch_v1.proto`` must contain)."""
    out = [
        "// FlutterWatch wire schemas, version 1. SI units in field names, integer ns times.",
        "// GENERATED from service/schemas/__init__.py by `python -m flutterwatch.service.schemas`; do not edit.",
        'syntax = "proto3";',
        "",
        f"package {PACKAGE};",
    ]
    for d in DEFS:
        out += ["", f"// {d.doc}"]
        if isinstance(d, Enum):
            out.append(f"enum {d.name} {{")
            for vname, number, doc in d.values:
                out += [f"  // {doc}", f"  {vname} = {number};"]
        else:
            out.append(f"message {d.name} {{")
            for f in d.fields:
                label = f"{f.label} " if f.label else ""
                out += [f"  // {f.doc}", f"  {label}{f.type} {f.name} = {f.number};"]
        out.append("}")
    return "\n".join(out) + "\n"
