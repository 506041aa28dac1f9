"""A sink's failures, as the pipeline counts them (``Pipeline._emit``): a failing sink is counted,
reported in the health counters (``sinks: {name: {errors, disabled, last_error}}``) and disabled
after repeated failures, while identification, alarms and the other sinks go on."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

SINK_MAX_CONSECUTIVE_ERRORS = 3  # a sink failing this many events in a row is disabled
SINK_MAX_ERRORS = 20  # ... or this many in all


@dataclass(slots=True)
class SinkHealth:
    """The failures of one sink (the pipeline's bookkeeping; reported in the health counters)."""

    name: str
    errors: int = 0
    consecutive: int = 0
    disabled: bool = False
    last_error: str = ""

    def failed(self, exc: BaseException) -> None:
        self.errors += 1
        self.consecutive += 1
        text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        self.last_error = f"{type(exc).__name__}: {' '.join(str(text).split())}"[:200]
        if self.consecutive >= SINK_MAX_CONSECUTIVE_ERRORS or self.errors >= SINK_MAX_ERRORS:
            self.disabled = True

    def as_dict(self) -> dict[str, Any]:
        return {"errors": self.errors, "disabled": self.disabled, "last_error": self.last_error}
