"""No command overwrites recorded data: the checks every output path passes before work starts.

Used by the commands (``flutterwatch.commands``) and by the campaign, which writes a folder of
outputs: an output that exists is refused unless ``--overwrite``, so is one that is an input of
the same command, a directory, or in a folder that does not exist or cannot be written.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Iterable
from pathlib import Path

from flutterwatch.service.errors import ConfigError


def check_outputs(
    outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
    overwrite: bool,
    *,
    make_parents: Collection[str] = (),
) -> None:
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


def check_not_inputs(
    outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
    inputs: Iterable[str | os.PathLike[str] | None],
) -> None:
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
