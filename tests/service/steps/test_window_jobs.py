"""Sliding windows on a background thread: the same estimates and alarms, in the same order.

The window thread changes when a window's result is applied, never what it is or where it sits
among the other estimates and alarms: the inline pipeline is the reference, compared exactly.
"""

from __future__ import annotations

import threading
import time

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from flutterwatch.identify.ssi import blas_limits
from flutterwatch.service import pipeline as pipeline_module
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.events import AlarmEvent, EstimateEvent, StatusEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.steps.window_jobs import WindowJobs
from flutterwatch.service.stream import Received
from tests.service.test_pipeline import CONFIG, Collect, labelled, received


def blas_threads() -> int:
    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def run(msgs, window_thread: bool, window_lag_s: float | None = None) -> Collect:
    sink = Collect()
    cfg = {**CONFIG, "monitor": {"window_alarm_level": "caution"}}
    p = Pipeline(
        config_from_dict(cfg),
        sinks=[sink],
        clock=VirtualClock(),
        run_id="monitor",
        window_thread=window_thread,
        window_lag_s=window_lag_s,
    )
    try:
        run_pipeline(msgs, p)
    finally:
        p.close()
    return sink


def outputs(sink: Collect) -> list[object]:
    """Estimates and alarms in the order the sinks got them."""
    return [
        e.estimate if isinstance(e, EstimateEvent) else (e.action, e.alarm)
        for e in sink.events
        if isinstance(e, (EstimateEvent, AlarmEvent))
    ]


@pytest.fixture(scope="module")
def msgs():
    # two test points and sliding windows of 4 s every 2 s between and across them
    return received(labelled(20.0, [(1.0, "TP1"), (8.0, ""), (11.0, "TP2"), (18.0, "")]))


@pytest.mark.parametrize("lag", [None, 0.0, 2.0, 30.0])
def test_the_window_thread_gives_the_inline_estimates_and_alarms_in_order(msgs, lag):
    inline = outputs(run(msgs, False))
    windows = [e for e in inline if getattr(e, "window", "") == "sliding"]
    assert len(windows) >= 7 and sum(getattr(e, "window", "") == "test_point" for e in inline) == 2
    assert outputs(run(msgs, True, lag)) == inline  # bit for bit, the sequence numbers too


def test_with_a_lag_the_results_come_at_data_times_reproducibly(msgs):
    # every event's position and every status snapshot the same in two runs: the lag makes
    # where a window's estimate lands depend on the data, not on the thread's speed
    def trace(sink: Collect) -> list[object]:
        return [
            (type(e).__name__, e.status["counts"] if isinstance(e, StatusEvent) else None)
            for e in sink.events
        ]

    a, b = run(msgs, True, 2.0), run(msgs, True, 2.0)
    assert trace(a) == trace(b)
    # and a sliding window's estimate comes once the data passed its end by the lag (2 s),
    # not before, and without waiting much longer (blocks of 0.125 s, the flight state in step)
    # (or at the end of the data, where finish() takes the rest)
    last = max(e.value.end_ns for e in a.events if isinstance(e, Received) and e.stream == "accel")
    received_end, checked = 0, 0
    for e in a.events:
        if isinstance(e, Received) and e.stream == "accel":
            received_end = max(received_end, e.value.end_ns)
        elif isinstance(e, EstimateEvent) and e.estimate.window == "sliding":
            due = e.estimate.window_end_ns + 2_000_000_000
            assert due <= received_end <= due + 500_000_000 or received_end == last
            checked += 1
    assert checked >= 7


def test_jobs_are_taken_in_order_and_an_error_comes_out_where_it_is_taken():
    jobs: WindowJobs[int] = WindowJobs(background=True)
    gate = threading.Event()

    def slow(v: int) -> int:
        gate.wait(5)
        return v

    def fail() -> int:
        raise RuntimeError("a bug")

    jobs.submit("a", 10, slow, 1)
    jobs.submit("b", 20, lambda: 2)
    time.sleep(0.05)
    assert list(jobs.take(None)) == []  # the first is not done: the second waits behind it
    gate.set()
    assert list(jobs.take(None, all_=True)) == [("a", 1), ("b", 2)]
    jobs.submit("c", 30, fail)
    with pytest.raises(RuntimeError, match="a bug"):
        list(jobs.take(None, all_=True))
    jobs.close()


def test_a_lag_takes_a_result_only_once_the_data_reach_it():
    jobs: WindowJobs[int] = WindowJobs(background=True, lag_ns=5)
    jobs.submit("a", 10, lambda: 1)
    time.sleep(0.05)
    assert list(jobs.take(14)) == [] and jobs.pending == 1
    assert list(jobs.take(15)) == [("a", 1)] and jobs.pending == 0
    inline: WindowJobs[int] = WindowJobs(background=False, lag_ns=5)
    inline.submit("a", 10, lambda: 1)
    assert list(inline.take(None)) == [("a", 1)]  # inline: applied at once
    with pytest.raises(ValueError, match="lag_ns"):
        WindowJobs(lag_ns=-1)


def test_windows_run_with_one_blas_thread_and_the_limit_is_lifted_after(msgs, monkeypatch):
    # an estimate computed with another BLAS thread count differs in its last bits: the window
    # thread must run with the pipeline's one thread even where the process has more, while the
    # pipeline's thread enters and leaves its own limits (the test points' estimators)
    seen: list[int] = []
    real = pipeline_module._identify_window

    def spy(*args):
        seen.append(blas_threads())
        return real(*args)

    monkeypatch.setattr(pipeline_module, "_identify_window", spy)
    with threadpool_limits(limits=2, user_api="blas"):
        if blas_threads() != 2:
            pytest.skip("this BLAS cannot run 2 threads")
        run(msgs, True, 2.0)
        assert blas_threads() == 2  # the hold ended with the last window taken
    assert len(seen) >= 7 and set(seen) == {1}


def test_a_thread_joining_the_blas_limit_shares_the_hold():
    with threadpool_limits(limits=2, user_api="blas"):
        if blas_threads() != 2:
            pytest.skip("this BLAS cannot run 2 threads")
        seen: list[int] = []

        def other() -> None:
            with blas_limits(1):
                seen.append(blas_threads())
            seen.append(blas_threads())  # its leaving did not lift the holder's limit

        with blas_limits(1):
            t = threading.Thread(target=other)
            t.start()
            t.join(5)
            seen.append(blas_threads())
        assert seen == [1, 1, 1]
        assert blas_threads() == 2  # the holder left last: restored
