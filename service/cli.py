"""The ``flutterwatch`` command: a thin dispatcher.

Each subcommand lives in ``service/commands/<name>.py`` and exposes ``help`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported only when their
subcommand runs, so ``flutterwatch predict`` does not pay for zenoh or rerun.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from predictor.errors import FlutterWatchError

# subcommand name -> module under service.commands, with its one-line help
COMMANDS: dict[str, str] = {
    "predict": "Rodden-Stahl transient strip (or p-k) loci of a model file",
    "recover": "rewrite a damaged or unfinished session MCAP as a finished, indexed file",
    "identify": "output-only modal identification (SSI-COV) of a CSV/.npy record",
    "monitor": "live monitoring: zenoh ingest, estimates vs predictions, alarms, MCAP session log",
    "replay": "replay a session MCAP through the monitor's pipeline: report, table, plot, rerun, zenoh",
    "screenshot": "headless PNG screenshot of a .rrd recording in rerun's viewer (needs mesa-vulkan-drivers)",
    "simulate": "simulated flight flutter test: accelerometer blocks and flight state over zenoh / MCAP",
    "campaign": "re-identify many session MCAPs as Dask tasks: campaign.json, campaign.png, campaign.rrd",
    "demo": "one-command demo: predict the BAH wing, fly a simulated flutter test, monitor it live",
}
# commands whose results must not depend on the process: one BLAS thread (a multi-threaded BLAS
# splits sums differently with the thread count, so the same samples could give estimates that
# differ in the last bits between the live monitor and its replay)
SINGLE_THREADED_BLAS = frozenset({"identify", "monitor", "replay"})


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flutterwatch",
        description="Flight-flutter-test monitoring: predict, simulate, monitor, replay.",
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
        module = importlib.import_module(f"service.commands.{name}")
        sub_action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        module.add_arguments(sub_action.choices[name])
    args = parser.parse_args(argv)
    module = importlib.import_module(f"service.commands.{args._module}")
    if args._module in SINGLE_THREADED_BLAS:
        import numpy  # noqa: F401 - load BLAS first: a limit applies to the libraries loaded
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
    try:
        return int(module.run(args) or 0)
    except FlutterWatchError as exc:
        print(f"flutterwatch {args._module}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flutterwatch {args._module}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
