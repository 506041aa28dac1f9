"""Regenerate ``flutterwatch_v1.proto`` from the declaration: ``python -m flutterwatch.service.schemas``."""

from flutterwatch.service.schemas import PROTO_PATH, render_proto

PROTO_PATH.write_text(render_proto(), encoding="utf-8")
print(f"wrote {PROTO_PATH}")
