"""Optional message authentication: an HMAC per message, keyed per aircraft.

For networks where zenoh's TLS with mutual authentication and access control (docs/deploy.md)
cannot be used, every published value can carry, as its zenoh attachment, an HMAC-SHA256 [1] of
its key expression and payload under a secret shared by the aircraft's sources and monitors
(``--auth-key FILE``). A monitor given the key drops every value whose tag is missing or wrong
before decoding it (counted as ``(stream, "unauthenticated")``), so nobody without the key can
inject or alter telemetry. It is **secondary to TLS + ACL**: it neither encrypts (anyone on the
network still reads the telemetry) nor stops a replay of captured messages (that is left to the
sequence checks and the stream guard), and the key must be distributed and kept like a
certificate's private key.

[1] RFC 2104, HMAC: Keyed-Hashing for Message Authentication; FIPS 180-4 (SHA-256).
"""

from __future__ import annotations

import hashlib
import hmac
from pathlib import Path

from flutterwatch.service.errors import ConfigError

PREFIX = b"fw-hmac-sha256:"
MIN_KEY_BYTES = 16


class MessageAuth:
    """Sign and verify ``(key expression, payload)`` with one secret (>= 16 bytes)."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if not isinstance(secret, bytes) or len(secret) < MIN_KEY_BYTES:
            raise ConfigError(f"an authentication key must be at least {MIN_KEY_BYTES} bytes")
        self._secret = secret

    @classmethod
    def from_file(cls, path: str | Path) -> MessageAuth:
        """The key file's bytes, surrounding whitespace stripped (e.g. 32 random bytes, or a
        line of hex made by ``openssl rand -hex 32``)."""
        p = Path(path)
        try:
            secret = p.read_bytes().strip()
        except OSError as exc:
            raise ConfigError(f"--auth-key {str(p)!r}: cannot read ({exc.strerror})") from None
        if len(secret) < MIN_KEY_BYTES:
            raise ConfigError(
                f"--auth-key {str(p)!r}: the key must be at least "
                f"{MIN_KEY_BYTES} bytes, got {len(secret)}"
            )
        return cls(secret)

    def tag(self, key_expr: str, payload: bytes) -> bytes:
        """The attachment for ``payload`` published on ``key_expr``."""
        mac = hmac.new(self._secret, key_expr.encode() + b"\0" + payload, hashlib.sha256)
        return PREFIX + mac.digest()

    def verify(self, key_expr: str, payload: bytes, attachment: bytes | None) -> bool:
        """Whether ``attachment`` is the tag of ``payload`` on ``key_expr``."""
        return attachment is not None and hmac.compare_digest(
            attachment, self.tag(key_expr, payload)
        )
