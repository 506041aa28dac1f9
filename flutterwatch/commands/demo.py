"""``flutterwatch demo``: the whole story on one machine, with no set-up (``docs/demo.md``)."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    from flutterwatch.demo import DEFAULT_MODEL, DEFAULT_OUT, DEFAULT_SPEEDUP

    p.add_argument(
        "--out",
        metavar="DIR",
        help=f"output folder (default {DEFAULT_OUT}, or {DEFAULT_OUT}-2, -3, ... when "
        "it holds an earlier run)",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=DEFAULT_SPEEDUP,
        metavar="N",
        help=f"fly N x faster than real time (default {DEFAULT_SPEEDUP:g})",
    )
    p.add_argument(
        "--port", type=int, metavar="P", help="zenoh port on 127.0.0.1 (default: a free one)"
    )
    p.add_argument("--seed", type=int, default=1, help="turbulence and noise seed (default 1)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the outputs of an earlier run in DIR (default: refuse, exit 2)",
    )
    p.add_argument("--model", default=str(DEFAULT_MODEL), help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    from flutterwatch.demo import DEFAULT_OUT, DemoConfig, fresh_out_dir, main

    out = (
        Path(args.out)
        if args.out is not None
        else (DEFAULT_OUT if args.overwrite else fresh_out_dir(DEFAULT_OUT))
    )
    if args.out is None and out != DEFAULT_OUT:
        print(
            f"flutterwatch demo: {DEFAULT_OUT} holds an earlier run (kept); writing to {out}",
            flush=True,
        )
    config = DemoConfig(
        out_dir=out,
        speedup=args.speedup,
        port=args.port,
        seed=args.seed,
        model_path=Path(args.model),
        overwrite=args.overwrite,
    )
    stop = threading.Event()
    old: dict[int, Any] = {}

    def on_signal(signum: int, frame: object) -> None:
        stop.set()  # main() stops the children in order (SIGTERM, then SIGKILL) and returns
        for s, h in old.items():  # a second Ctrl-C interrupts at once (the children still get
            signal.signal(s, h)  # SIGTERM from the kernel when the demo exits: PDEATHSIG)

    if threading.current_thread() is threading.main_thread():
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = main(config, stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0 if result.complete else 130
