"""``flutterwatch recover IN.mcap OUT.mcap``: rewrite a damaged session as a readable, indexed one."""

from __future__ import annotations

import argparse

from flutterwatch.commands._common import add_overwrite_argument, check_outputs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="damaged or unfinished session file (.mcap)")
    parser.add_argument("output", help="file to write (must differ from the input)")
    add_overwrite_argument(parser)


def run(args: argparse.Namespace) -> int:
    from flutterwatch.service.recording.recover import recover

    check_outputs([("OUT", args.output)], args.overwrite)
    report = recover(args.input, args.output)
    print(report.describe())
    lost = report.messages_lost
    if report.losses:
        what = "an unknown number of" if lost is None else str(lost)
        print(f"recovered {report.messages} messages; lost {report.bytes_lost} bytes ({what} msgs)")
    else:
        print(f"recovered {report.messages} messages; nothing lost")
    print(f"wrote {args.output}")
    return 0
