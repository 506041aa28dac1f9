"""The ``flutterwatch`` command: a thin dispatcher.

Each subcommand lives in ``flutterwatch/commands/<name>.py`` and exposes
``add_arguments(parser)`` and ``run(args) -> int``; the one-line help of every subcommand is
here, in :data:`COMMANDS` (one place). Modules are imported only when their
subcommand runs, so ``flutterwatch predict`` does not pay for zenoh or rerun.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from flutterwatch import __version__, logs
from flutterwatch.commands import _options
from flutterwatch.predictor.errors import FlutterWatchError

log = logging.getLogger("flutterwatch.cli")

# subcommand name -> module under flutterwatch.commands, with its one-line help
COMMANDS: dict[str, str] = {
    "predict": "Rodden-Stahl transient strip (or p-k) loci of a model file",
    "recover": "rewrite a damaged or unfinished session MCAP as a finished, indexed file",
    "identify": "output-only modal identification (SSI-COV) of a CSV/.npy record",
    "monitor": "live monitoring: zenoh ingest, estimates vs predictions, alarms, MCAP session log",
    "replay": "replay a session MCAP through the monitor's pipeline: report, table, plot, rerun, zenoh",
    "screenshot": "headless PNG screenshot of a .rrd recording in rerun's viewer (needs mesa-vulkan-drivers)",
    "simulate": "simulated flight flutter test: accelerometer blocks and flight state over zenoh / MCAP",
    "campaign": "re-identify many session MCAPs as Dask tasks: campaign.json, campaign.png, campaign.rrd",
    "update": "update a model from a session's measured modes: updated model (and loci) for the next flight",
    "demo": "one-command demo: predict the BAH wing, fly a simulated flutter test, monitor it live",
}
# commands whose results must not depend on the process: one BLAS thread (a multi-threaded BLAS
# splits sums differently with the thread count, so the same samples could give estimates that
# differ in the last bits between the live monitor and its replay)
SINGLE_THREADED_BLAS = frozenset({"identify", "monitor", "replay", "update"})


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flutterwatch",
        description="Flight-flutter-test monitoring: predict, simulate, monitor, replay.",
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"flutterwatch {__version__}",
        help="print the version and exit",
    )
    parser.add_argument(
        "--log-level",
        choices=logs.LEVELS,
        default=None,
        help="least level of the log lines on stderr (default: info, or $FLUTTERWATCH_LOG_LEVEL)",
    )
    parser.add_argument(
        "--log-format",
        choices=logs.FORMATS,
        default=None,
        help="text lines, or one JSON object per line for containers (default: "
        "text, or $FLUTTERWATCH_LOG_FORMAT)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        sp.set_defaults(_module=name)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    # two passes: find the subcommand, then let its module add its own arguments
    name = next((a for a in argv if a in COMMANDS), None)
    if name is not None:
        module = importlib.import_module(f"flutterwatch.commands.{name}")
        sub_action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        module.add_arguments(sub_action.choices[name])
        _options.add_common(sub_action.choices[name])  # --units; defaults shown in --help
    args = parser.parse_args(argv)
    module = importlib.import_module(f"flutterwatch.commands.{args._module}")
    name = args._module
    logs.configure(name, args.log_level, args.log_format)
    _one_line_warnings(name)
    _options.apply_common(args)
    if args._module in SINGLE_THREADED_BLAS:
        import numpy  # noqa: F401 - load BLAS first: a limit applies to the libraries loaded
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
    try:
        rc = int(module.run(args) or 0)
        sys.stdout.flush()  # a broken pipe shows here, not in the interpreter's exit
        return rc
    except FlutterWatchError as exc:
        return _error(name, str(exc))
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130
    except BrokenPipeError:  # `flutterwatch ... | head`: the reader left; not an error
        _silence_stdout()
        return 0
    # the last resort: what the loaders did not turn into a FlutterWatchError naming the file is
    # still the input's or the machine's fault, not a crash: one line, exit 2 (the fuzz test in
    # tests/commands fails if any of its inputs ends here: NET_MESSAGES)
    except UnicodeDecodeError as exc:
        return _error(name, f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})")
    except RecursionError:
        return _error(name, "an input file is nested too deeply")
    except MemoryError:
        return _error(name, "out of memory (the input is too large for this machine)")
    except OSError as exc:
        where = f" {exc.filename}" if exc.filename else ""
        return _error(name, f"cannot use{where}: {exc.strerror or exc}")


NET_MESSAGES = (
    "a file is not UTF-8 text (",
    "an input file is nested too deeply",
    "out of memory (the input",
    "cannot use",
)


def _one_line_warnings(name: str) -> None:
    """Python warnings (a damaged file, matplotlib, numpy) as ``flutterwatch NAME: warning: ...``
    lines, without the source line Python would print under each."""
    import warnings

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: object = None,
        line: str | None = None,
    ) -> None:
        log.warning(" ".join(str(message).split()))

    warnings.showwarning = show


def _error(name: str, message: str) -> int:
    text = " ".join(message.split())  # one line, whatever the message held
    if logging.getLogger("flutterwatch").handlers:
        log.error(text)
    else:  # before the logging is configured (the arguments themselves)
        print(f"flutterwatch {name}: error: {text}", file=sys.stderr)
    return 2


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the flush at exit is quiet."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
