"""Error classes of the service; the numerical core's errors are re-exported here."""

from flutterwatch.predictor.errors import (  # noqa: F401  (re-exported)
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


# --- wire validation: one subclass per failure kind; ``kind`` names the counter it feeds ---
WireError.kind = "wire"  # type: ignore[attr-defined]


class WireDecodeError(WireError):
    """The bytes are not a parseable message of the expected schema."""

    kind = "malformed"


class WireVersionError(WireError):
    """The message's schema_version is absent or not supported by this build."""

    kind = "version"


class WireSizeError(WireError):
    """A length disagrees: sample bytes vs n_samples x n_channels, or a size limit is exceeded."""

    kind = "size"


class WireValueError(WireError):
    """A field is NaN/inf, out of its range, of the wrong type, or a malformed string."""

    kind = "value"


class WireTimeError(WireError):
    """Times within one message are not increasing, or fall outside int64 nanoseconds."""

    kind = "time"


class WireChannelError(WireError):
    """Channel names and units disagree in count, are empty or repeated."""

    kind = "channels"


class WireEmptyError(WireError):
    """A block carries no samples or no channels."""

    kind = "empty"


class TransportError(FlutterWatchError, RuntimeError):
    """A zenoh session, publisher or subscriber could not be opened or used."""
