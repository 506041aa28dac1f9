"""Error classes of the numerical core (flutterwatch.service.errors re-exports them)."""


class FlutterWatchError(Exception):
    """Base of every error FlutterWatch raises on purpose."""


class ModelError(FlutterWatchError, ValueError):
    """A model file or model value is invalid; the message names the field and the constraint."""


class ConfigError(FlutterWatchError, ValueError):
    """An option or configuration value is invalid."""


class ComputationError(FlutterWatchError, RuntimeError):
    """A numerical step could not produce a trustworthy result (e.g. an eigensolver failed)."""


class DataError(FlutterWatchError, ValueError):
    """Measured data are unusable (too short, NaN, constant, clipped ...)."""
