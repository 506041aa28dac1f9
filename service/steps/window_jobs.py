"""Sliding windows identified in a worker process, their results taken in the pipeline's order.

A sliding window's identification is pure numerics on a copy of its samples (~70 ms for 16
channels at 1 kHz, ~0.2 s for the demo's BAH session over its loci's sub-bands), and it is most
of what a replay with sliding windows costs. Much of it is small numpy operations that hold the
GIL, so a thread gains little (measured: 1.06x); worker processes run it on the other cores while
the pipeline goes on with ingest, the test points' covariance sums and the sinks, and the live
monitor keeps reading while a window is identified. One worker is started with the pipeline;
another (up to ``workers``, default the CPU count) whenever every worker has a window queued
behind the one it is identifying, so a live monitor that keeps up uses one, and a replay as
fast as possible uses every core.

What a window's result changes (its estimate, its alarms, the counters) is applied on the
pipeline's thread, in the order the windows were submitted, and always before a later test point
is finished (:meth:`WindowJobs.take` with ``all_=True``), so the sequence of estimates and alarms
is the one the inline pipeline produces. The worker computes the same numbers (the same code and
libraries, one BLAS thread, the samples pickled exactly). When a result is applied:

* ``lag_ns`` None (the live monitor): as soon as it is ready, checked at every value received;
* ``lag_ns`` set (replay): once the data reach the window's end plus ``lag_ns``, waiting for it if
  need be; where the results land among the other events then depends on the data times only, so
  a replay's status snapshots and log times are reproducible as well as its estimates.

The worker is this module run as a program (``python -m``, not :mod:`multiprocessing`: no fork of
a process holding zenoh's threads, no re-import of the caller's main script, and it can start
from a daemonic Dask worker); jobs and results are pickles on a pipe, written and read by two
threads of the pipeline's process so that the pipeline never blocks on the pipe. It is started
when the pipeline is made; until it has imported the identification (~1 s) windows are
identified inline, so nothing waits for it. Where it cannot start, or dies, windows are
identified inline, the lost ones again: the estimates are the same either way. With
``workers=0`` a window is identified when submitted and applied at once (the pipeline's
unit tests).
"""

from __future__ import annotations

import importlib
import os
import pickle
import queue
import subprocess
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, BinaryIO, Generic, TypeVar

from flutterwatch.service.errors import ConfigError

T = TypeVar("T")


class WorkerLost(RuntimeError):
    """The worker process ended (killed, crashed) before it returned a job's result."""


@dataclass(slots=True)
class _Job(Generic[T]):
    key: Any  # what the pipeline needs to apply the result (the window, its label, its EAS)
    end_ns: int  # the window's end [ns, data time]
    fn: Callable[..., T]
    args: tuple[Any, ...]
    future: Future[T]


class _Worker:
    """The worker process and the two threads that feed it and read its results."""

    def __init__(self, context: Any, preload: tuple[str, ...]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", __name__],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
        )
        self.ready: Future[bool] = Future()
        self._futures: dict[int, Future[Any]] = {}
        self._lock = threading.Lock()
        self._next = 0
        self._out: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._out.put(pickle.dumps((context, preload), pickle.HIGHEST_PROTOCOL))
        self._dead = False
        threading.Thread(target=self._write, name="flutterwatch-window-in", daemon=True).start()
        threading.Thread(target=self._read, name="flutterwatch-window-out", daemon=True).start()

    def submit(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> Future[Any]:
        fut: Future[Any] = Future()
        with self._lock:
            if self._dead:
                raise WorkerLost("the window worker has ended")
            n = self._next
            self._next += 1
            self._futures[n] = fut
        self._out.put(pickle.dumps((n, fn, args), pickle.HIGHEST_PROTOCOL))
        return fut

    def _write(self) -> None:
        pipe = self.proc.stdin
        assert pipe is not None
        try:
            while (msg := self._out.get()) is not None:
                _write_msg(pipe, msg)
        except (OSError, ValueError):
            pass  # the worker is gone: the reader fails what was pending
        finally:
            try:
                pipe.close()
            except OSError:
                pass

    def _read(self) -> None:
        pipe = self.proc.stdout
        assert pipe is not None
        try:
            while (msg := _read_msg(pipe)) is not None:
                n, ok, value = pickle.loads(msg)
                if n < 0:
                    self.ready.set_result(True)
                    continue
                with self._lock:
                    fut = self._futures.pop(n)
                if ok:
                    fut.set_result(value)
                else:
                    fut.set_exception(value)
        except Exception as exc:  # noqa: BLE001 - a broken pipe or pickle: the worker is lost
            lost = WorkerLost(f"the window worker's results broke off: {type(exc).__name__}: {exc}")
        else:
            lost = WorkerLost(f"the window worker ended (exit code {self.proc.wait()})")
        with self._lock:
            self._dead = True
            pending, self._futures = list(self._futures.values()), {}
        if not self.ready.done():
            self.ready.set_exception(lost)
        for fut in pending:
            fut.set_exception(lost)

    @property
    def outstanding(self) -> int:
        """Jobs sent whose result has not come back."""
        with self._lock:
            return len(self._futures)

    def close(self) -> None:
        """End the worker at once (it holds nothing worth waiting for) and reap it; the writer
        thread ends at its end-of-input mark, the reader fails what was still pending."""
        self._out.put(None)
        self.proc.kill()
        self.proc.wait()


def _write_msg(pipe: BinaryIO, data: bytes) -> None:
    """One message on the pipe: its length (8 bytes, little-endian), then its bytes."""
    pipe.write(len(data).to_bytes(8, "little"))
    pipe.write(data)
    pipe.flush()


def _read_msg(pipe: BinaryIO) -> bytes | None:
    head = pipe.read(8)
    if len(head) < 8:
        return None
    size = int.from_bytes(head, "little")
    body = pipe.read(size)
    if len(body) < size:
        return None
    return body


def check_workers(workers: object, name: str = "workers") -> None:
    """A worker count is None (the CPU count) or an integer >= 0 (0: inline); ConfigError
    (a ValueError) otherwise."""
    if workers is not None and not (isinstance(workers, int) and workers >= 0):
        raise ConfigError(f"{name} must be None or an integer >= 0, got {workers!r}")


class WindowJobs(Generic[T]):
    """Window identifications, run inline or in one worker process, taken in order.

    Parameters
    ----------
    workers : worker processes at most (None: the CPU count; 0: none, each window identified at
        submission)
    lag_ns : None to take a result as soon as it is ready; else once the data reach the
        window's end plus this [ns] (deterministic), waiting for it then
    context : passed first to every job (sent to the worker once: the loci)
    preload : modules the worker imports before it says it is ready

    A job is ``fn(context, *args)``: a module-level function (picklable) that must not touch
    the pipeline's state.
    """

    def __init__(
        self,
        workers: int | None = 0,
        lag_ns: int | None = None,
        context: Any = None,
        preload: tuple[str, ...] = (),
    ) -> None:
        if lag_ns is not None and lag_ns < 0:
            raise ValueError(f"lag_ns must be None or >= 0, got {lag_ns}")
        self.lag_ns = lag_ns
        self.context = context
        self.preload = preload
        check_workers(workers)
        self.max_workers = workers if workers is not None else os.cpu_count() or 1
        self.in_worker = 0  # windows identified in a worker
        self.fallbacks = 0  # windows identified again inline, lost with a worker
        self.error = ""  # why the workers could not be used, "" when they could
        self._workers: list[_Worker] = []
        self._jobs: deque[_Job[T]] = deque()

    def start(self, wait: bool = False, timeout_s: float = 60.0) -> None:
        """Start the first worker now (it imports the identification meanwhile); ``wait``: until
        it is ready (or could not start)."""
        self._ready()
        if wait and self._workers:
            try:
                self._workers[0].ready.result(timeout_s)
            except Exception as exc:  # noqa: BLE001 - then inline, as when it cannot start
                self._give_up(exc)

    @property
    def background(self) -> bool:
        """Whether windows go to worker processes (``workers`` not 0)."""
        return self.max_workers > 0

    def health(self) -> dict[str, Any]:
        """For the health report (data only: which window ran where depends on timing)."""
        return {"worker": self.background, "fallbacks": self.fallbacks, "error": self.error}

    @property
    def workers(self) -> int:
        """Worker processes started (and not given up)."""
        return len(self._workers)

    @property
    def pending(self) -> int:
        """Windows submitted whose result was not taken yet."""
        return len(self._jobs)

    def submit(self, key: Any, end_ns: int, fn: Callable[..., T], *args: Any) -> None:
        """Identify a window: ``fn(context, *args)``, in the ready worker with the fewest
        windows outstanding; another worker is started (up to ``workers``) when every one
        has a window queued behind the one it is identifying."""
        fut: Future[T] | None = None
        ready = self._ready()
        if ready:
            w = min(ready, key=lambda w: w.outstanding)
            if w.outstanding >= 2 and len(ready) == len(self._workers) < self.max_workers:
                self._start_one()  # used once it has imported
            try:
                fut = w.submit(fn, args)
                self.in_worker += 1
            except WorkerLost as exc:
                self._give_up(exc)
        if fut is None:  # no worker (yet): here and now
            fut = self._inline(fn, args)
        self._jobs.append(_Job(key, end_ns, fn, args, fut))

    def take(
        self, data_end_ns: int | None, all_: bool = False, oldest: int = 0
    ) -> Iterator[tuple[Any, T]]:
        """The (key, result) of the windows due, oldest first; ``all_``: every one, waiting;
        ``oldest``: at least this many, waiting (a bound on what is in flight).

        A job that raised re-raises here (a bug in the identification, as it would inline); a
        job lost with a worker is identified again, inline (and the workers are given up)."""
        while self._jobs:
            job = self._jobs[0]
            if not (all_ or oldest > 0 or self._due(job, data_end_ns)):
                return
            oldest -= 1
            self._jobs.popleft()
            try:
                result = job.future.result()
            except WorkerLost as exc:
                self._give_up(exc)
                self.fallbacks += 1
                result = self._inline(job.fn, job.args).result()
            yield job.key, result

    def _due(self, job: _Job[T], data_end_ns: int | None) -> bool:
        if not self.background:
            return True
        if self.lag_ns is None:
            return job.future.done()
        return data_end_ns is not None and data_end_ns >= job.end_ns + self.lag_ns

    def _inline(self, fn: Callable[..., T], args: tuple[Any, ...]) -> Future[T]:
        fut: Future[T] = Future()
        try:
            fut.set_result(fn(self.context, *args))
        except BaseException as exc:  # noqa: BLE001 - re-raised by take(), like the worker's
            fut.set_exception(exc)
        return fut

    def _start_one(self) -> None:
        try:
            self._workers.append(_Worker(self.context, self.preload))
        except Exception as exc:  # noqa: BLE001 - no process: inline
            self._give_up(exc)

    def _ready(self) -> list[_Worker]:
        """The workers ready for a window (the first one started if none is)."""
        if not self.background or self.error:
            return []
        if not self._workers:
            self._start_one()
        out = []
        for w in self._workers:
            if not w.ready.done():
                continue
            exc = w.ready.exception()
            if exc is not None:
                self._give_up(exc)
                return []
            out.append(w)
        return out

    def _give_up(self, exc: BaseException) -> None:
        """A worker failed: every one is stopped, and windows are identified inline from now."""
        self.error = self.error or f"window worker unavailable: {type(exc).__name__}: {exc}"
        for w in self._workers:
            w.close()
        self._workers = []

    def close(self) -> None:
        """Stop the workers at once; windows not taken are dropped (the pipeline takes them all
        in ``finish``). A worker holds nothing worth waiting for, and one still importing would
        hold a stopping monitor for a second or more."""
        for w in self._workers:
            w.close()
        self._workers = []
        self._jobs.clear()


# --------------------------------------------------------------------------- the worker
def _serve(inp: BinaryIO, out: BinaryIO) -> None:
    """The worker's loop: the context and the modules to import, then jobs until end of input."""
    msg = _read_msg(inp)
    if msg is None:
        return
    context, preload = pickle.loads(msg)
    for name in preload:
        importlib.import_module(name)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")  # as the pipeline's estimators

    def send(n: int, ok: bool, value: Any) -> None:
        try:
            data = pickle.dumps((n, ok, value), pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # noqa: BLE001 - an unpicklable exception: say what it was
            data = pickle.dumps((n, False, RuntimeError(f"{value!r} ({exc})")))
        _write_msg(out, data)

    send(-1, True, None)
    while (msg := _read_msg(inp)) is not None:
        n, fn, args = pickle.loads(msg)
        try:
            value, ok = fn(context, *args), True
        except Exception as exc:  # noqa: BLE001 - re-raised in the pipeline where it is taken
            value, ok = exc, False
        send(n, ok, value)


def main() -> None:
    import signal

    # Ctrl-C reaches the whole process group: the pipeline decides when its workers stop
    # (end of input), a worker does not die with a traceback of its own
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = os.fdopen(os.dup(1), "wb")  # the results' pipe; what the jobs print goes to stderr
    os.dup2(2, 1)
    _serve(sys.stdin.buffer, out)


if __name__ == "__main__":
    main()
