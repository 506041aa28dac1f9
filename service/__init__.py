"""FlutterWatch service: wire format, live identification, alarms, sinks, CLI."""
