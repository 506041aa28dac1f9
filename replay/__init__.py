"""Replay of recorded MCAP sessions through the service pipeline."""
