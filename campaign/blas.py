"""One BLAS thread while any task of this process runs, safely across threads.

A task's numbers must not depend on the worker: a multi-threaded BLAS splits sums differently
with its thread count (the reason ``replay`` runs with one thread, flutterwatch/cli.py). Two traps:

* a worker of several threads (an in-process cluster, ``dask worker --nthreads 2``) runs tasks
  concurrently in one process, where ``threadpoolctl.threadpool_limits`` as a context manager per
  task is not safe: the first task to finish restores the old limit under the others. Here the
  limit is set by the first task to enter and restored by the last one to leave;
* OpenBLAS (0.3.31, pthreads) ignores a thread count set from another thread once the main
  thread has set one (measured; threads do see the main thread's setting). Worker processes are
  fine (the nanny starts them with ``OPENBLAS_NUM_THREADS=1``, nothing sets a count in their
  main thread), but an in-process cluster must set it from the main thread:
  :func:`flutterwatch.campaign.cluster.open_client` holds :func:`main_thread_limit` for its lifetime.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_lock = threading.Lock()
_active = 0
_limiter: Any = None


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    global _active, _limiter
    from threadpoolctl import threadpool_limits

    with _lock:
        if _active == 0:
            _limiter = threadpool_limits(limits=1, user_api="blas")
        _active += 1
    try:
        yield
    finally:
        with _lock:
            _active -= 1
            if _active == 0:
                _limiter.restore_original_limits()
                _limiter = None


def main_thread_limit() -> Any:
    """One BLAS thread for the whole process, set from the calling (main) thread; call
    ``restore_original_limits()`` on the result to undo it."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")
