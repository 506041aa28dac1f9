"""zenoh plumbing: session configuration, publishers that never drop silently, the status queryable.

Configuration is explicit (see ``docs/wire.md``): multicast and gossip scouting are off, and every
listener and connection is named, so a session never opens a port on a non-loopback interface
unless told to. :class:`ZenohConfig` builds the ``zenoh.Config`` for three modes:

* ``"peer"`` (default): one side ``listen``, the other ``connect``; ``connect/retry`` makes a
  restarted listener's data resume in ~0.2 s;
* ``"client"``: ``connect`` to a router (zenohd, or a Python session in ``"router"`` mode);
* ``"router"``: ``listen`` for clients (used for tests of the router topology).

Publishers use ``CongestionControl.BLOCK``: zenoh's default (DROP) loses frames under load without
telling anyone; with BLOCK a slow link slows the publisher instead. The subscriber side lives in
:mod:`flutterwatch.service.sources.zenoh_source`.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Self

import zenoh

from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError, TransportError

Mode = Literal["peer", "client", "router"]
MODES: tuple[Mode, ...] = ("peer", "client", "router")
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})")


def check_endpoint(endpoint: str) -> str:
    """Validate a zenoh locator such as ``tcp/127.0.0.1:7447`` (``unixsock-stream/PATH`` too)."""
    if not isinstance(endpoint, str):
        raise ConfigError(f"endpoint must be a string, got {type(endpoint).__name__}")
    if endpoint.startswith("unixsock-stream/") and len(endpoint) > len("unixsock-stream/"):
        return endpoint
    m = _ENDPOINT.fullmatch(endpoint)
    if m is None or int(m.group(3)) > 65535:
        raise ConfigError(
            f"endpoint {endpoint!r} must look like 'tcp/HOST:PORT' (protocols tcp, udp, tls, "
            "quic, ws, or unixsock-stream/PATH; port 0..65535)"
        )
    return endpoint


@dataclass(frozen=True, slots=True)
class ZenohConfig:
    """A validated zenoh session configuration.

    Attributes
    ----------
    mode : ``"peer"``, ``"client"`` or ``"router"``
    listen : endpoints to listen on (peer, router); e.g. ``("tcp/127.0.0.1:7447",)``
    connect : endpoints to connect to (peer, client)
    retry_period_init_ms, retry_period_max_ms, retry_period_increase_factor : ``connect/retry``
        back-off for lost or not-yet-listening endpoints [ms, ms, -]
    exit_on_failure : for ``connect``: fail at open if an endpoint is unreachable; default False
        for peers (they wait for the listener) and True for clients (no router is an error)
    multicast_scouting, gossip_scouting : off unless asked for
    base_file : a zenoh configuration file (json5) to start from, e.g. with TLS certificates and
        access control for a real deployment; mode, endpoints, scouting and retry are then set on
        top of it as above (so a file cannot switch scouting back on by accident)
    """

    mode: Mode = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    retry_period_init_ms: int = 100
    retry_period_max_ms: int = 500
    retry_period_increase_factor: float = 1.5
    exit_on_failure: bool | None = None
    multicast_scouting: bool = False
    gossip_scouting: bool = False
    base_file: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"zenoh mode {self.mode!r} must be one of {MODES}")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str):
                value = (value,)
            object.__setattr__(self, name, tuple(check_endpoint(e) for e in value))
        if self.mode == "client" and (self.listen or not self.connect):
            raise ConfigError(
                "a zenoh client connects to a router: give connect endpoints and no listen"
            )
        if self.mode == "router" and not self.listen:
            raise ConfigError("a zenoh router needs at least one listen endpoint")
        if self.mode == "peer" and not (self.listen or self.connect):
            raise ConfigError(
                f"a zenoh peer needs a listen or connect endpoint (e.g. {DEFAULT_ENDPOINT}); "
                "scouting is off, so it would find nobody"
            )
        if not 1 <= self.retry_period_init_ms <= self.retry_period_max_ms:
            raise ConfigError(
                f"connect retry periods must satisfy 1 <= init ({self.retry_period_init_ms}) "
                f"<= max ({self.retry_period_max_ms}) ms"
            )
        if not self.retry_period_increase_factor >= 1.0:
            raise ConfigError(
                f"connect retry increase factor {self.retry_period_increase_factor} must be >= 1"
            )

    def json5(self) -> dict[str, Any]:
        """The configuration as zenoh key -> value pairs (what :meth:`to_zenoh` inserts)."""
        exit_on_failure = (
            self.exit_on_failure if self.exit_on_failure is not None else self.mode == "client"
        )
        return {
            "mode": self.mode,
            "scouting/multicast/enabled": self.multicast_scouting,
            "scouting/gossip/enabled": self.gossip_scouting,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
            "connect/exit_on_failure": exit_on_failure,
            "connect/retry": {
                "period_init_ms": self.retry_period_init_ms,
                "period_max_ms": self.retry_period_max_ms,
                "period_increase_factor": self.retry_period_increase_factor,
            },
        }

    def to_zenoh(self) -> zenoh.Config:
        """A fresh ``zenoh.Config`` (never the default one, which scouts and listens widely)."""
        if self.base_file is None:
            conf = zenoh.Config()
        else:
            try:
                conf = zenoh.Config.from_file(self.base_file)
            except (zenoh.ZError, OSError, ValueError) as exc:
                raise ConfigError(f"zenoh configuration file {self.base_file}: {exc}") from None
        for key, value in self.json5().items():
            conf.insert_json5(key, json.dumps(value))
        return conf


def open_session(config: ZenohConfig) -> zenoh.Session:
    """Open a zenoh session; failures become a :class:`TransportError` naming the endpoints."""
    try:
        return zenoh.open(config.to_zenoh())
    except zenoh.ZError as exc:
        where = f"listen={list(config.listen)} connect={list(config.connect)}"
        raise TransportError(f"cannot open zenoh {config.mode} session ({where}): {exc}") from None


def encoding_for(value_type: type) -> zenoh.Encoding:
    """``application/protobuf`` with the schema name, e.g. ``;flutterwatch.v1.AccelBlock``."""
    return zenoh.Encoding.APPLICATION_PROTOBUF.with_schema(wire.schema_name(value_type))


class Publisher:
    """Publish one stream of wire values with blocking congestion control.

    Parameters
    ----------
    session : an open zenoh session
    key : key expression, e.g. ``Keys(...).accel``
    value_type : the wire type published (``wire.AccelBlock`` ...); checked on every put
    cache_samples : if > 0, an advanced publisher (``zenoh.ext``, marked unstable upstream) that
        keeps the last ``cache_samples`` values for late-joining advanced subscribers and sends
        heartbeats for their miss detection; 0 for a plain publisher
    heartbeat_s : heartbeat period of the advanced publisher's miss detection [s]
    auth : sign every value (its HMAC as the zenoh attachment, :mod:`flutterwatch.service.auth`), or None
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        value_type: type,
        *,
        cache_samples: int = 0,
        heartbeat_s: float = 0.5,
        auth: Any = None,
    ) -> None:
        if value_type not in wire.SCHEMA_OF:
            raise ConfigError(f"{value_type!r} is not a wire value type")
        if isinstance(cache_samples, bool) or not isinstance(cache_samples, int):
            raise ConfigError(f"cache_samples must be an integer, got {cache_samples!r}")
        if cache_samples < 0:
            raise ConfigError(f"cache_samples = {cache_samples} must be >= 0")
        self.key = key
        self.value_type = value_type
        self.auth = auth
        self.encoding = encoding_for(value_type)
        self.advanced = cache_samples > 0
        self.published = 0
        try:
            if self.advanced:
                from zenoh import ext

                self._pub: Any = ext.declare_advanced_publisher(
                    session,
                    key,
                    encoding=self.encoding,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    cache=ext.CacheConfig(
                        max_samples=cache_samples,
                        replies_config=ext.RepliesConfig(
                            congestion_control=zenoh.CongestionControl.BLOCK
                        ),
                    ),
                    sample_miss_detection=ext.MissDetectionConfig(
                        heartbeat=heartbeat_s, sporadic_heartbeat=None
                    ),
                    publisher_detection=True,
                )
            else:
                self._pub = session.declare_publisher(
                    key,
                    encoding=self.encoding,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
        except zenoh.ZError as exc:
            raise TransportError(f"cannot declare a publisher on {key!r}: {exc}") from None

    def put(self, value: wire.WireValue) -> None:
        """Encode and publish ``value`` (blocks while the link is congested)."""
        if type(value) is not self.value_type:
            raise ConfigError(
                f"publisher on {self.key!r} sends {self.value_type.__name__}, "
                f"got {type(value).__name__}"
            )
        self.put_encoded(wire.encode(value))

    def put_encoded(self, data: bytes) -> None:
        """Publish already-encoded bytes (e.g. replayed from MCAP) without re-encoding."""
        try:
            if self.auth is None:
                self._pub.put(data)
            else:
                self._pub.put(data, attachment=self.auth.tag(self.key, bytes(data)))
        except zenoh.ZError as exc:
            raise TransportError(f"publishing on {self.key!r} failed: {exc}") from None
        self.published += 1

    def wait_matching(self, timeout_s: float = 5.0) -> bool:
        """Wait until a subscriber matches this key (values put before that are not delivered).

        Returns whether one matched within ``timeout_s`` [s].

        Raises
        ------
        ConfigError
            For an advanced publisher: zenoh.ext has no matching status (late subscribers fetch
            the cache instead).
        """
        if self.advanced:
            raise ConfigError("an advanced publisher has no matching status; rely on its cache")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._pub.matching_status.matching:  # (the status object itself is always true)
                return True
            time.sleep(0.01)
        return bool(self._pub.matching_status.matching)

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed: nothing left to undeclare

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


StatusProvider = Callable[[], Mapping[str, Any]]


class StatusQueryable:
    """Answer ``get`` on ``key`` with the JSON of ``provider()`` (a mapping of JSON values).

    The provider runs on zenoh's thread, so it must be quick (a snapshot, not a computation). An
    exception in it is replied as an error, never raised into zenoh.
    """

    def __init__(self, session: zenoh.Session, key: str, provider: StatusProvider) -> None:
        self.key = key
        self._provider = provider
        self.replies = 0
        self.errors = 0
        try:
            self._q = session.declare_queryable(key, self._on_query)
        except zenoh.ZError as exc:
            raise TransportError(f"cannot declare a queryable on {key!r}: {exc}") from None

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            payload = json.dumps(dict(self._provider()), allow_nan=False)
        except Exception as exc:  # noqa: BLE001 - whatever the provider raised is replied
            self.errors += 1
            query.reply_err(f"status unavailable: {type(exc).__name__}: {exc}")
            return
        query.reply(query.key_expr, payload, encoding=zenoh.Encoding.APPLICATION_JSON)
        self.replies += 1

    def close(self) -> None:
        try:
            self._q.undeclare()
        except zenoh.ZError:
            pass


def query_status(session: zenoh.Session, key: str, timeout_s: float = 2.0) -> list[dict[str, Any]]:
    """The JSON objects replied by every status queryable on ``key`` (empty if none answers).

    Raises
    ------
    TransportError
        If a queryable replies with an error or with something that is not a JSON object.
    """
    return [_status_reply(reply, key) for reply in session.get(key, timeout=timeout_s)]


def _status_reply(reply: Any, key: str) -> dict[str, Any]:
    """One status reply's JSON object; TransportError for an error reply or anything else."""
    if reply.ok is None:
        err = reply.err.payload.to_string() if reply.err is not None else "?"
        raise TransportError(f"status query on {key!r} failed: {err}")
    text = reply.ok.payload.to_string()
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TransportError(f"status reply on {key!r} is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise TransportError(f"status reply on {key!r} is not a JSON object: {text[:80]!r}")
    return value


#: a finished source that sees no status queryable within this long waits no more [s]
NO_MONITOR_S = 2.0


def wait_delivered(
    session: zenoh.Session,
    status_key: str,
    last: Mapping[str, tuple[str, int]],
    timeout_s: float,
    poll_s: float = 0.2,
) -> str:
    """Wait until every monitor answering ``status_key`` has taken ``last`` in: per stream, the
    run id and sequence number of the last value published (its status
    ``ingest.source.latest``). zenoh has no delivery receipt and its queues can still hold the
    last values when a publisher closes (measured: a loaded monitor's source closed with 456 of
    5520 blocks unsent), so a finished source asks before it closes. A monitor whose ingest
    backpressures zenoh (``--on-full block``) may not answer for a while: the wait goes on as
    long as a status queryable matches the key (zenoh's matching status), answering or not.

    Returns ``"delivered"``, ``"no monitor"`` (no status queryable matched within
    ``NO_MONITOR_S``: nothing to wait for) or ``"timeout"`` (a monitor still lacked some, or
    did not answer, after ``timeout_s`` [s]).
    """
    start = time.monotonic()
    try:
        querier = session.declare_querier(status_key, timeout=max(poll_s, 1.0))
    except zenoh.ZError as exc:
        raise TransportError(f"cannot query {status_key!r}: {exc}") from None
    try:
        while True:
            waited = time.monotonic() - start
            if not querier.matching_status.matching:
                if waited >= min(NO_MONITOR_S, timeout_s):
                    return "no monitor"
            else:
                try:
                    replies = [_status_reply(r, status_key) for r in querier.get()]
                except (TransportError, UnicodeDecodeError):
                    replies = []  # a reply that is no status: not delivered (yet)
                if replies and all(_has(r, last) for r in replies):
                    return "delivered"
            if time.monotonic() - start >= timeout_s:
                return "timeout"
            time.sleep(poll_s)
    finally:
        try:
            querier.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed


def _has(status: dict[str, Any], last: Mapping[str, tuple[str, int]]) -> bool:
    latest: Any = status
    for key in ("ingest", "source", "latest"):
        latest = latest.get(key) if isinstance(latest, dict) else None
    if not isinstance(latest, dict):
        return False
    for stream, (run_id, seq) in last.items():
        got = latest.get(stream)
        if not (isinstance(got, dict) and got.get("run_id") == run_id):
            return False
        if not (isinstance(got.get("seq"), int) and got["seq"] >= seq):
            return False
    return True
