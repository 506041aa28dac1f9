"""The pipeline's steps: decode, segment, identify, match, alarms (pure; no I/O, time injected)."""
