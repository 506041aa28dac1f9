"""The live service: stream contract, wire format, pipeline steps, sinks, recording, transport."""
