"""Sliding windows identified on a background thread, their results taken in the pipeline's order.

A sliding window's identification is pure numerics on a copy of its samples (~70 ms for 16
channels at 1 kHz, several times that for 32 channels at 2 kHz), and most of it runs in LAPACK,
BLAS and scipy's filters, which release the GIL. On a background thread it overlaps with the
pipeline's own work (ingest, the test points' covariance sums, the sinks): the live monitor keeps
reading while a window is identified, and a replay runs faster on a second core.

What a window's result changes (its estimate, its alarms, the counters) is applied on the
pipeline's thread, in the order the windows were submitted, and always before a later test point
is finished (:meth:`WindowJobs.take` with ``all_=True``), so the sequence of estimates and alarms
is the one the inline pipeline produces. When a result is applied:

* ``lag_ns`` None (the live monitor): as soon as it is ready, checked at every value received;
* ``lag_ns`` set (replay): once the data reach the window's end plus ``lag_ns``, waiting for it if
  need be; where the results show up among the other events then depends on the data times only,
  so a replay's status snapshots and log times are reproducible as well as its estimates.

With ``background=False`` a window is identified when submitted and applied at once (the
pipeline of version one, and what the unit tests of the pipeline use).

**BLAS threads.** An estimate computed with another BLAS thread count differs in its last bits,
and OpenBLAS does not reliably take a thread count set from a thread other than the one that set
it last. So the submitting thread holds the limit (``blas_threads``, one by default, as the
estimators' own) from the first window submitted until the last one is taken: the window
thread's estimators then run inside that hold (:func:`flutterwatch.identify.ssi.blas_limits`
shares it) and never set the count themselves.
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from flutterwatch.identify.ssi import blas_limits

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class _Job(Generic[T]):
    key: Any  # what the pipeline needs to apply the result (the window, its label, its EAS)
    end_ns: int  # the window's end [ns, data time]
    future: Future[T]


class WindowJobs(Generic[T]):
    """Window identifications, run inline or on one background thread, taken in order.

    Parameters
    ----------
    background : identify on a background thread (else at submission)
    lag_ns : None to take a result as soon as it is ready; else once the data reach the
        window's end plus this [ns] (deterministic), waiting for it then
    blas_threads : the BLAS thread limit held while windows are in flight (background only)
    """

    def __init__(
        self, background: bool = False, lag_ns: int | None = None, blas_threads: int | None = 1
    ) -> None:
        if lag_ns is not None and lag_ns < 0:
            raise ValueError(f"lag_ns must be None or >= 0, got {lag_ns}")
        self.lag_ns = lag_ns
        self._pool = (
            ThreadPoolExecutor(1, thread_name_prefix="flutterwatch-window") if background else None
        )
        self._jobs: deque[_Job[T]] = deque()
        self._blas_threads = blas_threads
        self._hold: contextlib.ExitStack | None = None

    @property
    def background(self) -> bool:
        return self._pool is not None

    @property
    def pending(self) -> int:
        """Windows submitted whose result was not taken yet."""
        return len(self._jobs)

    def submit(self, key: Any, end_ns: int, fn: Callable[..., T], *args: Any) -> None:
        """Identify a window: ``fn(*args)`` (pure: it must not touch the pipeline's state)."""
        if self._pool is not None:
            if self._hold is None:
                self._hold = contextlib.ExitStack()
                self._hold.enter_context(blas_limits(self._blas_threads))
            fut = self._pool.submit(fn, *args)
        else:
            fut = Future()
            try:
                fut.set_result(fn(*args))
            except BaseException as exc:  # noqa: BLE001 - re-raised by take(), like the thread's
                fut.set_exception(exc)
        self._jobs.append(_Job(key, end_ns, fut))

    def take(self, data_end_ns: int | None, all_: bool = False) -> Iterator[tuple[Any, T]]:
        """The (key, result) of the windows due, oldest first; ``all_``: every one, waiting.

        A job that raised re-raises here (a bug in the identification, as it would inline)."""
        while self._jobs:
            job = self._jobs[0]
            if not (all_ or self._due(job, data_end_ns)):
                return
            self._jobs.popleft()
            try:
                result = job.future.result()
            finally:
                self._release()
            yield job.key, result

    def _release(self) -> None:
        if self._hold is not None and not self._jobs:
            self._hold.close()  # nothing in flight: the limit as it was
            self._hold = None

    def _due(self, job: _Job[T], data_end_ns: int | None) -> bool:
        if self._pool is None:
            return True
        if self.lag_ns is None:
            return job.future.done()
        return data_end_ns is not None and data_end_ns >= job.end_ns + self.lag_ns

    def close(self) -> None:
        """Stop the thread; windows not taken are dropped (the pipeline takes them all in
        ``finish``)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._jobs.clear()
        self._release()
