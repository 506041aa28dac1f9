"""Child process for the two-process zenoh tests: publishes deterministic accel blocks.

usage: python zenoh_peer.py MODE ENDPOINT_ROLE ENDPOINT PREFIX COUNT N_SAMPLES N_CHANNELS CACHE
  MODE          peer | client
  ENDPOINT_ROLE listen | connect
  CACHE         0 for a plain publisher, > 0 for an advanced publisher with that cache
Prints "ready" once a subscriber matches (or, with a cache, at once), then publishes COUNT blocks
as fast as BLOCK congestion control allows, prints "sent <sha256 of all sample bytes>", and, with a
cache, stays alive until its standard input closes (so a late subscriber can fetch the cache).
"""

import hashlib
import sys

import numpy as np

from flutterwatch.service import transport, wire


def block(run_id: str, seq: int, n: int, c: int) -> wire.AccelBlock:
    # distinct, exactly representable float32 values per block
    base = np.arange(n * c, dtype=np.float64).reshape(n, c)
    samples = ((base + seq * n * c) % 16_777_216).astype(np.float32) * np.float32(0.5)
    names = tuple(f"ch{i}" for i in range(c))
    return wire.AccelBlock(run_id, seq, seq * n * 1_000_000, 1000.0, names, ("m/s^2",) * c, samples)


def main() -> None:
    mode, role, endpoint, prefix = sys.argv[1:5]
    count, n, c, cache = (int(a) for a in sys.argv[5:9])
    cfg = transport.ZenohConfig(mode=mode, **{role: (endpoint,)})
    keys = wire.Keys(prefix, "test")
    run_id = wire.new_run_id()
    with transport.open_session(cfg) as session:
        pub = transport.Publisher(session, keys.accel, wire.AccelBlock, cache_samples=cache)
        if cache == 0 and not pub.wait_matching(10.0):
            print("no subscriber", flush=True)
            sys.exit(3)
        print("ready", flush=True)
        digest = hashlib.sha256()
        for seq in range(count):
            b = block(run_id, seq, n, c)
            digest.update(b.samples.tobytes())
            pub.put(b)
        print(f"sent {digest.hexdigest()}", flush=True)
        if cache:
            sys.stdin.read()  # keep the cache alive until the test is done
        pub.close()


if __name__ == "__main__":
    main()
