"""Sources of wire values: zenoh (live) and MCAP (replay), with per-stream sequence checks."""
