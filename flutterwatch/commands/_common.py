"""Argument helpers shared by the commands: a band, zenoh endpoints, and the output files
(never overwritten unless ``--overwrite``, checked before any work starts)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import threading
from collections.abc import Collection, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from flutterwatch.service.errors import ConfigError

if TYPE_CHECKING:  # zenoh is imported only when a session is built
    from flutterwatch.service.transport import ZenohConfig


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
    p.add_argument("--auth-key", metavar="FILE",
                   help="the aircraft's shared secret (>= 16 bytes): sign every published value "
                        "and drop received ones without a valid HMAC (secondary to TLS + ACL; "
                        "docs/deploy.md)")


def load_auth(path: str | None) -> Any:
    """The :class:`flutterwatch.service.auth.MessageAuth` of ``--auth-key``, or None (a bad file: one line)."""
    if path is None:
        return None
    from flutterwatch.service.auth import MessageAuth

    return MessageAuth.from_file(path)


def _zenoh_config(mode: str, connect: str | None, listen: str | None,
                  default: Literal["listen", "connect"]) -> ZenohConfig:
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
    p.add_argument("--overwrite", action="store_true",
                   help="replace output files that already exist (default: refuse, exit 2)")


def check_outputs(outputs: Iterable[tuple[str, str | os.PathLike[str] | None]], overwrite: bool,
                  *, make_parents: Collection[str] = ()) -> None:
    """Refuse, before any work starts, an output that exists (unless ``overwrite``) or that
    cannot be written: a directory, a missing or unwritable parent folder.

    ``outputs`` are (option name, path) pairs, e.g. ``("--mcap", args.mcap)``; a None path is
    skipped. ``make_parents``: the options whose missing parent folder the command creates, so
    only its nearest existing ancestor must be a writable folder.

    Raises
    ------
    ConfigError
        Naming the option, the path and what is wrong (one line).
    """
    seen: dict[Path, str] = {}
    for flag, path in outputs:
        if path is None:
            continue
        p = Path(path)
        where = f"{flag} {str(path)!r}"
        key = p.resolve() if p.parent.exists() else p
        if key in seen:
            raise ConfigError(f"{where}: the same file as {seen[key]}")
        seen[key] = flag
        if p.is_dir():
            raise ConfigError(f"{where} is a directory, not a file")
        if p.exists() or p.is_symlink():
            if not overwrite:
                raise ConfigError(f"{where} already exists; give --overwrite to replace it")
            if not os.access(p, os.W_OK):
                raise ConfigError(f"{where} exists and is not writable")
        parent = p.parent
        if flag in make_parents:
            while not parent.exists() and parent != parent.parent:
                parent = parent.parent
        if not parent.exists():
            raise ConfigError(f"{where}: folder {str(parent)!r} does not exist")
        if not parent.is_dir():
            raise ConfigError(f"{where}: {str(parent)!r} is not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigError(f"{where}: folder {str(parent)!r} is not writable")
        if parent == p.parent and not p.exists():
            _probe(p, where)


def check_not_inputs(outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
                     inputs: Iterable[str | os.PathLike[str] | None]) -> None:
    """Refuse an output that is one of the command's input files (even with ``--overwrite``)."""
    ins = [i for i in inputs if i is not None]
    for flag, path in outputs:
        if path is None:
            continue
        for i in ins:
            try:
                same = os.path.samefile(path, i)
            except OSError:  # one of them does not exist: not the same file
                same = False
            if same:
                raise ConfigError(f"{flag} {str(path)!r} is the input file {str(i)!r}")


def _probe(p: Path, where: str) -> None:
    """Create and remove ``p``: the only sure test that it can be written (a read-only file
    system, /proc, a root-squashed share pass the permission bits)."""
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot create the file ({exc.strerror})") from None
    os.close(fd)
    p.unlink(missing_ok=True)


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
