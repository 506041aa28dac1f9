"""Argument helpers shared by the commands: a band, zenoh endpoints, and the output files
(never overwritten unless ``--overwrite``, checked before any work starts)."""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from flutterwatch.service.errors import ConfigError
from flutterwatch.service.outputs import check_not_inputs, check_outputs  # noqa: F401 (the commands' one import)

if TYPE_CHECKING:  # zenoh is imported only when a session is built
    from flutterwatch.service.transport import ZenohConfig


def parse_band(text: str) -> tuple[float, float]:
    """``LO:HI`` [Hz] -> (lo, hi); range checks are the estimator's."""
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--band must be LO:HI in Hz, got {text!r}") from None
    return lo, hi


def zenoh_config(
    mode: str,
    connect: str | None,
    listen: str | None,
    default: Literal["listen", "connect"],
    base_file: str | None = None,
) -> ZenohConfig:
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


def add_key_arguments(p: argparse.ArgumentParser, *, recorded: bool = False) -> None:
    """``--aircraft``, ``--prefix``: the key expressions ``<prefix>/<aircraft>/<stream>``.

    ``recorded``: replay's ``--publish``, whose defaults are the recorded keys.
    """
    g = p.add_argument_group("keys", "the zenoh key expressions <prefix>/<aircraft>/<stream>")
    if recorded:
        g.add_argument(
            "--aircraft", help="--publish: aircraft key chunk (default: the recorded one)"
        )
        g.add_argument("--prefix", help="--publish: key prefix (default: the recorded one)")
    else:
        g.add_argument("--aircraft", default="default", help="aircraft key chunk")
        g.add_argument("--prefix", default="flutterwatch", help="key prefix")


def add_zenoh_arguments(
    p: argparse.ArgumentParser,
    *,
    listen_help: str,
    connect_help: str,
    mode_help: str = "zenoh mode (client: through a router, needs --connect)",
) -> None:
    """The zenoh session: ``--listen`` or ``--connect``, ``--mode``, ``--zenoh-config``,
    ``--auth-key`` (one group, the same in every command that talks zenoh)."""
    g = p.add_argument_group("zenoh", "the zenoh session (peer on loopback by default)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--listen", metavar="ENDPOINT", help=listen_help)
    where.add_argument("--connect", metavar="ENDPOINT", help=connect_help)
    g.add_argument("--mode", choices=("peer", "client"), default="peer", help=mode_help)
    add_zenoh_config_argument(g)  # type: ignore[arg-type]


def add_rerun_arguments(p: argparse.ArgumentParser) -> None:
    """``--rrd FILE`` or ``--viewer URL``: where the rerun overlay goes."""
    g = p.add_argument_group("rerun", "the overlay: a recording file or a running viewer")
    out = g.add_mutually_exclusive_group()
    out.add_argument("--rrd", help="rerun recording to write (.rrd; compacted on close)")
    out.add_argument(
        "--viewer", help="stream to a running rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy"
    )


def add_dask_arguments(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--scheduler ADDRESS`` or ``--workers N``: where the Dask tasks run (campaign and
    ``predict --monte-carlo``)."""
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://dask-scheduler:8786",
    )
    where.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )


def add_zenoh_config_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="zenoh json5 configuration to start from (TLS, access control; "
        "mode and endpoints come from the other options)",
    )
    p.add_argument(
        "--auth-key",
        metavar="FILE",
        help="the aircraft's shared secret (>= 16 bytes): sign every published value "
        "and drop received ones without a valid HMAC (secondary to TLS + ACL; "
        "docs/deploy.md)",
    )


def load_auth(path: str | None) -> Any:
    """The :class:`flutterwatch.service.auth.MessageAuth` of ``--auth-key``, or None (a bad file: one line)."""
    if path is None:
        return None
    from flutterwatch.service.auth import MessageAuth

    return MessageAuth.from_file(path)


def _zenoh_config(
    mode: str, connect: str | None, listen: str | None, default: Literal["listen", "connect"]
) -> ZenohConfig:
    from flutterwatch.service.transport import DEFAULT_ENDPOINT, ZenohConfig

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


# --------------------------------------------------------------------------- output files
def add_overwrite_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace output files that already exist (default: refuse, exit 2)",
    )


def session_folder(session_dir: str, run_id: str, start_ns: int) -> Path:
    """The folder of one run under ``--session-dir``: ``DIR/<UTC start>-<run id>``, e.g.
    ``/data/sessions/20261215T130205Z-4f2c...``; new for every run (a restart too)."""
    import datetime

    start = datetime.datetime.fromtimestamp(start_ns / 1e9, datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(session_dir) / f"{start}-{run_id}"


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while the block runs (the command finishes cleanly:
    end-of-stream sent, files closed); a second signal gets the previous handlers, so a second
    Ctrl-C interrupts at once. Off the main thread (tests) no handler is installed."""
    stop = threading.Event()
    old: dict[int, Any] = {}

    def on_signal(signum: int, frame: object) -> None:
        stop.set()
        for s, h in old.items():
            signal.signal(s, h)

    if threading.current_thread() is threading.main_thread():
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)
