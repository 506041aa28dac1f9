"""``--publish``: the recorded accelerometer, flight-state and status streams back onto zenoh.

A pipeline sink (it sees every replayed :class:`Received` value, in replay order and at the
replay's pace) that republishes each value on the target aircraft's keys with blocking
congestion control (:class:`flutterwatch.service.transport.Publisher`): nothing is dropped on the way; a slow
subscriber slows the replay down instead.

**Run ids.** By default the recorded payload bytes go out verbatim: the recorded publishers' run
ids and sequence numbers, so a monitor exercised with them sees bit for bit what the recording
monitor saw (gaps, restarts and all) and computes the same estimates. With ``new_run_id`` every
recorded run id is mapped to a fresh one (the same recorded run always to the same new id, so a
recorded publisher restart stays a restart), for a long-running monitor that has already seen the
recorded runs and would otherwise count the replayed values as stale or duplicate.

**End of stream.** The recorded status messages are republished too (with ``new_run_id``, the
run ids an end-of-stream notice names are mapped like the values'), except a notice naming no
sequence numbers (an older source's): it would end the streams wherever it arrives, and it can
arrive before the last values (another key; the stream checks may hold values back), so it is
held. If no end-of-stream notice was published, one is published at :meth:`PublishSink.close`
naming the last sequence number published on each stream
(:mod:`flutterwatch.service.steps.end_of_stream`), so a monitor run with its default
exit-on-end-of-stream stops once it has received everything the replay sent.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from typing import Any

import zenoh

from flutterwatch.service import wire
from flutterwatch.service.errors import TransportError
from flutterwatch.service.events import Event
from flutterwatch.service.steps.end_of_stream import (
    StreamEnd,
    end_of_stream_payload,
    is_end_of_stream,
    stream_ends,
)
from flutterwatch.service.stream import Received
from flutterwatch.service.transport import Publisher, wait_delivered

log = logging.getLogger(__name__)

TYPES: dict[str, type] = {
    "accel": wire.AccelBlock,
    "flight": wire.FlightState,
    "status": wire.StatusMsg,
}


class PublishSink:
    """Republish replayed values on ``keys`` (see the module docstring).

    Parameters
    ----------
    session : an open zenoh session
    keys : the aircraft's key expressions to publish on
    new_run_id : map the recorded run ids to fresh ones (re-encoding), else send the recorded bytes
    linger_s : wait this long after the last value before the publishers close [s] (zenoh sends
        asynchronously; closing at once can cut the tail)
    drain_s : at close, wait at most this long for the monitors answering the status query to
        have taken in the last values (``transport.wait_delivered``; 0: do not ask) [s]
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: wire.Keys,
        *,
        new_run_id: bool = False,
        linger_s: float = 0.3,
        auth: Any = None,
        drain_s: float = 120.0,
    ) -> None:
        self.keys = keys
        self._session = session
        self.new_run_id = new_run_id
        self.linger_s = linger_s
        self._pubs = {
            s: Publisher(session, keys.key(s), t, auth=auth)  # type: ignore[arg-type]
            for s, t in TYPES.items()
        }
        self._run_map: dict[str, str] = {}
        self.published: dict[str, int] = {s: 0 for s in TYPES}
        self._eos_sent = False
        self._last_run = ""
        self._last: dict[str, StreamEnd] = {}  # stream -> (run id, seq) of the last value sent
        self._closed = False
        self.drain_s = drain_s

    def wait_subscribers(self, timeout_s: float) -> None:
        """Wait until a subscriber matches the accel and flight keys.

        Raises
        ------
        TransportError
            If none matched within ``timeout_s`` [s] (values put before are lost).
        """
        deadline = time.monotonic() + timeout_s
        for s in ("accel", "flight"):
            if not self._pubs[s].wait_matching(max(deadline - time.monotonic(), 0.0)):
                raise TransportError(
                    f"--publish: no subscriber matched {self.keys.key(s)!r} "
                    f"within {timeout_s:g} s (is the monitor running, on the "
                    "same endpoint and aircraft?)"
                )
        time.sleep(0.2)  # the monitor's other subscribers are declared at the same time

    def _run(self, recorded: str) -> str:
        if not self.new_run_id:
            return recorded
        out = self._run_map.get(recorded)
        if out is None:
            out = self._run_map[recorded] = wire.new_run_id()
        return out

    def handle(self, event: Event) -> None:
        if not isinstance(event, Received) or event.stream not in self._pubs:
            return
        v: Any = event.value
        if event.stream == "status" and is_end_of_stream(v) and stream_ends(v) is None:
            return  # names no values: replaced by one naming them, at close
        self._last_run = self._run(v.run_id)
        if event.stream == "status" and is_end_of_stream(v) and self.new_run_id:
            payload = wire.encode(
                dataclasses.replace(v, run_id=self._last_run, payload_json=self._mapped_eos(v))
            )
        elif self.new_run_id:
            payload = wire.encode(dataclasses.replace(v, run_id=self._last_run))
        else:
            payload = event.payload
        self._last[event.stream] = StreamEnd(self._last_run, v.seq)
        self._pubs[event.stream].put_encoded(payload)
        self.published[event.stream] += 1
        if event.stream == "status" and is_end_of_stream(v):
            self._eos_sent = True

    def _mapped_eos(self, v: wire.StatusMsg) -> str:
        """A recorded end-of-stream notice's payload with its run ids mapped like the values'."""
        p = v.payload()
        if isinstance(p.get("run_id"), str):
            p["run_id"] = self._run(p["run_id"])
        table = p.get("streams")
        if isinstance(table, dict):
            for entry in table.values():
                if isinstance(entry, dict) and isinstance(entry.get("run_id"), str):
                    entry["run_id"] = self._run(entry["run_id"])
        return json.dumps(p)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if not self._eos_sent:
                data = {s: e for s, e in self._last.items() if s != "status"}
                msg = wire.StatusMsg(
                    self._last_run or wire.new_run_id(),
                    0,
                    time.time_ns(),
                    end_of_stream_payload(data, source="flutterwatch replay"),
                )
                self._pubs["status"].put(msg)
                self.published["status"] += 1
                self._eos_sent = True
                self._last["status"] = StreamEnd(msg.run_id, msg.seq)
            if self.drain_s > 0 and self._last:
                # zenoh's queues may still hold the last values: wait until the monitors that
                # answer the status query have them (transport.wait_delivered)
                got = wait_delivered(
                    self._session,
                    self.keys.status,
                    {s: (e.run_id, e.last_seq) for s, e in self._last.items()},
                    self.drain_s,
                )
                if got == "timeout":
                    log.warning(
                        f"--publish: a monitor had not received the last values {self.drain_s:g} "
                        "s after the end (closing anyway)"
                    )
            time.sleep(self.linger_s)
        finally:
            for p in self._pubs.values():
                p.close()
