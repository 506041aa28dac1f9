"""What a recorded session holds for a replay: its data, the monitor's settings, its loci.

The live monitor (:func:`flutterwatch.service.monitor.open_mcap`) writes the configuration it ran with as the
``flutterwatch.config`` metadata record (``run_id``, ``prefix``, ``aircraft``, ``pipeline_json``
...) and the loci file as the ``loci.json`` attachment. A replay uses both by default, so that it
takes the same decisions as the live run; ``--alarm-config`` and ``--loci`` override them.

Damage is never silent: :func:`open_recorded` captures the reader's
:class:`~flutterwatch.service.recording.reader.RecordingWarning` texts into
:attr:`RecordedSession.warnings` (the command prints them), and a file with nothing to replay is a
:class:`RecordingError`.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from flutterwatch.service import wire
from flutterwatch.service.config import PipelineConfig, config_from_dict
from flutterwatch.service.errors import ConfigError, RecordingError, WireError
from flutterwatch.service.recording.reader import RecordingWarning, SessionReader
from flutterwatch.service.sources.mcap_source import MONITOR_OUTPUT_TOPICS, STREAM_OF_SCHEMA

CONFIG_METADATA = "flutterwatch.config"
LOCI_ATTACHMENT = "loci.json"


@dataclass(frozen=True, slots=True)
class RecordedSession:
    """A session file opened for replay.

    Attributes
    ----------
    path : the file
    reader : the open reader (complete or recovered)
    warnings : what the reader found damaged (one text per warning; empty for a sound file)
    topics : stream -> recorded topic, for the streams present
    keys : the recorded aircraft's keys (from the metadata, else from the accel topic)
    monitor_run_id : the recording monitor's run id ("" when not recorded)
    config_json : the recorded pipeline configuration (file shape), or None
    loci_bytes : the recorded loci file, or None
    config_problem : why the recorded configuration cannot be used (it was recorded, by the
        metadata or the monitor's messages in the file, but cannot be read), or None
    loci_problem : why the recorded loci cannot be used (the monitor ran with a loci file but the
        attachment is missing or unreadable), or None
    """

    path: str
    reader: SessionReader
    warnings: tuple[str, ...]
    topics: dict[str, str]
    keys: wire.Keys
    monitor_run_id: str
    config_json: dict[str, Any] | None
    loci_bytes: bytes | None
    config_problem: str | None = None
    loci_problem: str | None = None

    def pipeline_config(self) -> PipelineConfig:
        """The recorded configuration (defaults when the file was not written by a monitor).

        Raises
        ------
        RecordingError
            If the monitor's configuration was recorded but cannot be read: the replay stops
            rather than run with defaults that the live monitor did not use (``--alarm-config``
            gives one).
        """
        if self.config_problem is not None:
            raise RecordingError(
                f"{self.path}: {self.config_problem}; give --alarm-config "
                "(the configuration to replay with)"
            )
        if self.config_json is None:
            return PipelineConfig()
        try:
            return config_from_dict(self.config_json)
        except ConfigError as exc:
            raise RecordingError(
                f"{self.path}: the recorded configuration is not valid: {exc}; give --alarm-config"
            ) from None

    def first_data_ns(self) -> int:
        """Data time of the first recorded accelerometer block (log order) [ns]."""
        for m in self.reader.messages([self.topics["accel"]]):
            try:
                return int(wire.decode_accel(m.data).t0_ns)
            except WireError:
                continue
        raise RecordingError(f"{self.path}: no decodable accelerometer block")


def open_recorded(
    path: str | Path, *, on_damage: Literal["recover", "raise"] = "recover"
) -> RecordedSession:
    """Open ``path`` for replay (see the module docstring).

    Raises
    ------
    RecordingError
        Not an MCAP file, unreadable, no readable message, no accelerometer stream, or (with
        ``on_damage="raise"``) any damage.
    """
    p = Path(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecordingWarning)
        reader = SessionReader(p, on_damage=on_damage)
    texts = tuple(str(w.message) for w in caught if issubclass(w.category, RecordingWarning))
    if reader.report.messages == 0:
        raise RecordingError(
            f"{p}: nothing to replay, no readable message ({reader.report.describe()})"
        )
    topics: dict[str, str] = {}
    for topic, schema in reader.topics.items():
        stream = STREAM_OF_SCHEMA.get(schema)
        if stream is not None and topic.rpartition("/")[2] not in MONITOR_OUTPUT_TOPICS:
            topics.setdefault(stream, topic)
    if "accel" not in topics:
        raise RecordingError(
            f"{p}: not a FlutterWatch session, no accelerometer stream "
            f"(topics: {sorted(reader.topics) or 'none'})"
        )
    meta = reader.metadata.get(CONFIG_METADATA, {})
    config_json, config_problem, loci_problem = _recorded_configuration(reader, meta, topics)
    keys = _keys(meta, topics["accel"], p)
    loci = next((a.data for a in reader.attachments if a.name == LOCI_ATTACHMENT), None)
    if loci is None and meta.get("loci_file"):
        loci_problem = (
            f"the monitor ran with the loci {meta['loci_file']!r} but the session's "
            f"{LOCI_ATTACHMENT} attachment is missing or unreadable"
        )
    return RecordedSession(
        str(p),
        reader,
        texts,
        topics,
        keys,
        meta.get("run_id", ""),
        config_json,
        loci,
        config_problem,
        loci_problem,
    )


def _recorded_configuration(
    reader: SessionReader, meta: dict[str, str], topics: dict[str, str]
) -> tuple[dict[str, Any] | None, str | None, str | None]:
    """The recorded pipeline configuration, or why it cannot be used; and whether the loci
    cannot be known (the configuration record itself is lost)."""
    by_monitor = bool(meta) or "estimate" in topics or "alarm" in topics
    if not meta:
        if not by_monitor:  # e.g. `simulate --mcap`: no monitor ran, the defaults are right
            return None, None, None
        lost = (
            "its metadata is damaged"
            if any("metadata" in x.reason for x in reader.report.losses)
            else "its metadata record is missing"
        )
        what = f"the session was recorded by a monitor but {lost}"
        return (
            None,
            f"{what}: the configuration it ran with is unknown",
            (f"{what}: the loci it ran with are unknown"),
        )
    text = meta.get("pipeline_json")
    if not text:
        return None, "the recorded configuration (pipeline_json) is missing", None
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        return None, f"the recorded configuration (pipeline_json) is not JSON ({exc})", None
    if not isinstance(data, dict):
        return None, "the recorded configuration (pipeline_json) is not a JSON object", None
    return data, None, None


def _keys(meta: dict[str, str], accel_topic: str, path: Path) -> wire.Keys:
    if meta.get("prefix") and meta.get("aircraft"):
        return wire.Keys(meta["prefix"], meta["aircraft"])
    parts = accel_topic.rsplit("/", 2)
    if len(parts) == 3 and parts[2] == "accel":
        try:
            return wire.Keys(parts[0], parts[1])
        except ConfigError:
            pass
    return wire.Keys()


def load_loci(
    session: RecordedSession, loci_path: str | None
) -> tuple[Any | None, dict[str, Any] | None]:
    """The loci to match against and their description for the report.

    ``loci_path`` (``--loci``) overrides the loci recorded in the session; with neither, there is
    no matching (and no deviation alarm).
    """
    from flutterwatch.predictor.locifile import read_loci

    if loci_path is not None:
        loci = read_loci(loci_path)
        return loci, {"file": loci_path, "model": loci.model, "source": "--loci"}
    if session.loci_problem is not None:
        raise RecordingError(
            f"{session.path}: {session.loci_problem}; give --loci (the loci to replay with)"
        )
    if session.loci_bytes is None:
        return None, None
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d) / LOCI_ATTACHMENT
        tmp.write_bytes(session.loci_bytes)
        loci = read_loci(tmp)
    meta = session.reader.metadata.get(CONFIG_METADATA, {})
    return loci, {
        "file": meta.get("loci_file") or f"{session.path}:{LOCI_ATTACHMENT}",
        "model": loci.model,
        "source": "recorded",
    }


def test_point_range(session: RecordedSession, test_point_id: str) -> tuple[int, int]:
    """The data-time span ``[start, end]`` [ns] of a recorded test point.

    From the recording monitor's test-point estimate of that id when there is one (its exact
    window, also for a steadiness-detected ``autoN`` point), else from the flight states
    labelled with it (first to last).

    Raises
    ------
    ConfigError
        If the session holds no such test point (the message lists the ones it holds).
    """
    spans: dict[str, list[int]] = {}
    labels: dict[str, list[int]] = {}
    wanted = [t for s, t in session.topics.items() if s in ("estimate", "flight")]
    for m in session.reader.messages(wanted):
        try:
            v = m.decode()
        except WireError:
            continue
        if isinstance(v, wire.EstimateMsg) and v.window == "test_point":
            spans.setdefault(v.test_point_id, [v.window_start_ns, v.window_end_ns])
        elif isinstance(v, wire.FlightState) and v.test_point_id:
            span = labels.setdefault(v.test_point_id, [v.time_ns, v.time_ns])
            span[0], span[1] = min(span[0], v.time_ns), max(span[1], v.time_ns)
    found = spans.get(test_point_id) or labels.get(test_point_id)
    if found is None:
        known = sorted(set(spans) | set(labels))
        raise ConfigError(
            f"--test-point {test_point_id!r} is not in {session.path} "
            f"(recorded test points: {', '.join(known) or 'none'})"
        )
    return int(found[0]), int(found[1])
