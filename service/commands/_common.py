"""Argument helpers shared by the commands (one parser for a band, one for zenoh endpoints)."""

from __future__ import annotations

from typing import Literal

from service.errors import ConfigError
from service.transport import DEFAULT_ENDPOINT, ZenohConfig


def parse_band(text: str) -> tuple[float, float]:
    """``LO:HI`` [Hz] -> (lo, hi); range checks are the estimator's."""
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--band must be LO:HI in Hz, got {text!r}") from None
    return lo, hi


def zenoh_config(mode: str, connect: str | None, listen: str | None,
                 default: Literal["listen", "connect"]) -> ZenohConfig:
    """The session of a command from ``--mode``, ``--connect`` and ``--listen``.

    ``client`` needs ``--connect`` (the router); in peer mode an explicit ``--listen`` or
    ``--connect`` wins, otherwise the command's ``default`` role on ``DEFAULT_ENDPOINT`` (a
    monitor listens, a source connects to it).
    """
    if mode == "client":
        if not connect:
            raise ConfigError("--mode client needs --connect ENDPOINT (the router)")
        return ZenohConfig(mode="client", connect=(connect,))
    if listen:
        return ZenohConfig(mode="peer", listen=(listen,))
    if connect:
        return ZenohConfig(mode="peer", connect=(connect,))
    if default == "listen":
        return ZenohConfig(mode="peer", listen=(DEFAULT_ENDPOINT,))
    return ZenohConfig(mode="peer", connect=(DEFAULT_ENDPOINT,))
