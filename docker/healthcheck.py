"""Container health check of the monitor: does its status queryable answer through the router?

usage: python /app/docker/healthcheck.py --connect tcp/router:7447 --key flutterwatch/bah/status

Exit 0 when at least one monitor replies on KEY within the timeout, 1 when none does (or the
router cannot be reached), printing one line either way. The reply is the monitor's JSON status
(estimates, alarms, health), so "healthy" means the monitor's zenoh side is alive and reachable
from the router, not merely that its process exists.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="healthcheck", description=__doc__.splitlines()[0])
    p.add_argument("--connect", required=True, help="router endpoint, e.g. tcp/router:7447")
    p.add_argument("--key", required=True, help="status key, e.g. flutterwatch/bah/status")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for a reply")
    args = p.parse_args(argv)

    from flutterwatch.service import transport
    from flutterwatch.service.errors import FlutterWatchError

    try:
        cfg = transport.ZenohConfig("client", connect=(args.connect,))
        with transport.open_session(cfg) as session:
            replies = transport.query_status(session, args.key, timeout_s=args.timeout)
    except FlutterWatchError as exc:
        print(f"unhealthy: {exc}")
        return 1
    if not replies:
        print(f"unhealthy: no status reply on {args.key} via {args.connect}")
        return 1
    print(f"healthy: {len(replies)} status repl{'y' if len(replies) == 1 else 'ies'} on {args.key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
