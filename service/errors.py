"""Error classes of the service; the numerical core's errors are re-exported here."""

from predictor.errors import (  # noqa: F401  (re-exported)
    ComputationError,
    ConfigError,
    DataError,
    FlutterWatchError,
    ModelError,
)


class WireError(FlutterWatchError, ValueError):
    """A wire message failed validation (size, version, NaN, time order, channel count ...)."""


class RecordingError(FlutterWatchError, ValueError):
    """An MCAP recording is truncated, corrupted or not a FlutterWatch session."""
