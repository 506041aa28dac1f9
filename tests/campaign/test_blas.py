"""Every task runs with one BLAS thread, on process workers and on the threads of an in-process
cluster, even when the main thread had set another count before (OpenBLAS then ignores a count
set from a worker thread: the campaign's estimates differed from replay's in the last bits, now
and then, until the in-process cluster set the limit from the main thread)."""

from __future__ import annotations

import numpy as np  # noqa: F401 - BLAS loaded, so that threadpoolctl sees it
from threadpoolctl import threadpool_info, threadpool_limits

from flutterwatch.campaign.blas import single_threaded_blas
from flutterwatch.campaign.cluster import ClusterConfig, open_client


def blas_threads(_: int = 0) -> list[int]:
    with single_threaded_blas():
        return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})


def test_in_process_workers_run_tasks_with_one_blas_thread_and_restore_it():
    with threadpool_limits(limits=2, user_api="blas"):
        with open_client(ClusterConfig(workers=2, processes=False)) as client:
            seen = client.gather(client.map(blas_threads, range(8), pure=False))
        assert seen == [[1]] * 8
        assert sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}) == [
            2
        ]  # the caller's count is back


def test_process_workers_run_tasks_with_one_blas_thread():
    with open_client(ClusterConfig(workers=2)) as client:
        seen = client.gather(client.map(blas_threads, range(4), pure=False))
    assert seen == [[1]] * 4
