"""Argument helpers shared by the commands (one parser for a band, one for zenoh endpoints)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Literal

from service.errors import ConfigError

if TYPE_CHECKING:  # zenoh is imported only when a session is built
    from service.transport import ZenohConfig


def parse_band(text: str) -> tuple[float, float]:
    """``LO:HI`` [Hz] -> (lo, hi); range checks are the estimator's."""
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--band must be LO:HI in Hz, got {text!r}") from None
    return lo, hi


def zenoh_config(mode: str, connect: str | None, listen: str | None,
                 default: Literal["listen", "connect"], base_file: str | None = None) -> ZenohConfig:
    """The session of a command from ``--mode``, ``--connect`` and ``--listen``.

    ``client`` needs ``--connect`` (the router); in peer mode an explicit ``--listen`` or
    ``--connect`` wins, otherwise the command's ``default`` role on ``DEFAULT_ENDPOINT`` (a
    monitor listens, a source connects to it). ``base_file`` (``--zenoh-config``) is a zenoh
    json5 file the session starts from (TLS, access control), checked here so that a bad file is
    a one-line error before anything starts.
    """
    cfg = _zenoh_config(mode, connect, listen, default)
    if base_file is None:
        return cfg
    import dataclasses

    cfg = dataclasses.replace(cfg, base_file=base_file)
    cfg.to_zenoh()  # parse it now
    return cfg


def add_zenoh_config_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--zenoh-config", metavar="FILE",
                   help="zenoh json5 configuration to start from (TLS, access control; "
                        "mode and endpoints come from the other options)")


def _zenoh_config(mode: str, connect: str | None, listen: str | None,
                  default: Literal["listen", "connect"]) -> ZenohConfig:
    from service.transport import DEFAULT_ENDPOINT, ZenohConfig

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
