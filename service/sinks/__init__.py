"""Sinks of the service pipeline (MCAP session log, rerun, zenoh, report)."""
