"""The Dask client of a campaign or a Monte-Carlo prediction.

By default a :class:`distributed.LocalCluster` on 127.0.0.1 (worker processes, one thread each:
the identification and the eigen-solutions are single-threaded BLAS work, so a process per core
is the unit of parallelism); with ``scheduler`` an existing Dask scheduler
(``tcp://host:8786``, e.g. the compose ``dask`` profile, docs/deploy.md).
"""

from __future__ import annotations

import importlib.util
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from flutterwatch.campaign.blas import main_thread_limit
from flutterwatch.service.errors import ConfigError

SCHEDULER_SCHEMES = ("tcp://", "tls://", "inproc://")


@dataclass(frozen=True, slots=True)
class ClusterConfig:
    """Where the tasks run.

    Attributes
    ----------
    scheduler : address of an existing scheduler (``tcp://host:8786``); None: a LocalCluster
    workers : LocalCluster worker count; None: one per core (at most 8)
    processes : LocalCluster workers as processes (True) or threads of this process (False)
    connect_timeout_s : how long to wait for an existing scheduler [s]
    """

    scheduler: str | None = None
    workers: int | None = None
    processes: bool = True
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.scheduler is not None:
            if not self.scheduler.startswith(SCHEDULER_SCHEMES):
                raise ConfigError(
                    f"--scheduler must be an address like tcp://host:8786, got {self.scheduler!r}"
                )
            if self.workers is not None:
                raise ConfigError(
                    "give --scheduler or --workers, not both (an existing "
                    "scheduler has its own workers)"
                )
        if self.workers is not None and not (
            isinstance(self.workers, int) and 1 <= self.workers <= 256
        ):
            raise ConfigError(f"--workers must be an integer 1..256, got {self.workers!r}")


def default_workers() -> int:
    import os

    return max(1, min(8, len(os.sched_getaffinity(0))))


def dashboard_of(client: Any, local: bool) -> str | None:
    """The dashboard address, or None when there is none (a local cluster without bokeh:
    ``pip install -e '.[dashboard]'``)."""
    if local and importlib.util.find_spec("bokeh") is None:
        return None
    try:
        info = client.scheduler_info()
    except Exception:  # noqa: BLE001 - only for a printed line
        return None
    if "dashboard" not in info.get("services", {}):
        return None
    return str(client.dashboard_link)


def describe_local(workers: int) -> str:
    return f"LocalCluster ({workers} worker{'s' if workers != 1 else ''})"


def n_workers(client: Any) -> int:
    return len(client.scheduler_info().get("workers", {}))


@contextmanager
def open_client(config: ClusterConfig) -> Iterator[Any]:
    """A connected :class:`distributed.Client` (closed, with its cluster, on exit).

    Raises
    ------
    ConfigError
        The scheduler cannot be reached within ``connect_timeout_s``.
    """
    from distributed import Client, LocalCluster

    if config.scheduler is not None:
        try:
            client = Client(config.scheduler, timeout=config.connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(
                f"cannot reach the Dask scheduler {config.scheduler} ({type(exc).__name__}: {exc})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    # worker processes talk tcp on 127.0.0.1 only; threads of this process talk inproc
    where = {"host": "127.0.0.1"} if config.processes else {}
    cluster = LocalCluster(
        n_workers=config.workers or default_workers(),
        threads_per_worker=1,
        processes=config.processes,
        **where,
        # always a free port on 127.0.0.1 (None would still serve HTTP on :8787, all interfaces)
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.ERROR,
        worker_dashboard_address=None,
    )
    # worker threads of this process: BLAS limited from this (main) thread, see campaign/blas.py
    limit = None if config.processes else main_thread_limit()
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
        if limit is not None:
            limit.restore_original_limits()
