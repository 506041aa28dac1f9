"""Sliding windows in a worker process: the same estimates and alarms, in the same order.

The worker changes where a window is identified and when its result is applied, never what it
is or where it sits among the other estimates and alarms: the inline pipeline is the reference,
compared exactly.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from threadpoolctl import threadpool_info

from flutterwatch.service import pipeline as pipeline_module
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.events import AlarmEvent, EstimateEvent, StatusEvent
from flutterwatch.service.pipeline import Pipeline
from flutterwatch.service.steps import window_jobs
from flutterwatch.service.steps.window_jobs import WindowJobs
from flutterwatch.service.stream import Received
from tests.service.test_pipeline import CONFIG, Collect, labelled, received


def run(msgs, worker: bool, lag_s: float | None = None) -> tuple[Pipeline, Collect]:
    sink = Collect()
    cfg = {**CONFIG, "monitor": {"window_alarm_level": "caution"}}
    p = Pipeline(
        config_from_dict(cfg),
        sinks=[sink],
        clock=VirtualClock(),
        run_id="monitor",
        window_workers=None if worker else 0,
        window_lag_s=lag_s,
    )
    p.window_jobs.start(wait=True)  # else the first windows of a short run go inline
    try:
        for r in msgs:
            p.process(r)
            if worker and lag_s is None:
                time.sleep(0.002)  # a live source's pace: results come back between values
        p.finish()
    finally:
        p.close()
    return p, sink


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


@pytest.fixture(scope="module")
def inline(msgs):
    return outputs(run(msgs, False)[1])


@pytest.mark.parametrize("lag", [None, 0.0, 2.0, 30.0])
def test_the_worker_gives_the_inline_estimates_and_alarms_in_order(msgs, inline, lag):
    windows = [e for e in inline if getattr(e, "window", "") == "sliding"]
    assert len(windows) >= 7 and sum(getattr(e, "window", "") == "test_point" for e in inline) == 2
    assert any(isinstance(e, tuple) for e in inline)  # alarms among them
    p, sink = run(msgs, True, lag)
    assert p.window_jobs.in_worker == len(windows)  # every one identified in the worker ...
    assert outputs(sink) == inline  # ... bit for bit, the sequence numbers too
    assert p.health()["window_worker"] == {"worker": True, "fallbacks": 0, "error": ""}


def test_windows_in_flight_are_bounded_and_the_outputs_stay_the_same(msgs, inline, monkeypatch):
    # a lag longer than the run would hold every window: the bound takes the oldest first
    monkeypatch.setattr(pipeline_module, "MAX_WINDOWS_IN_FLIGHT", 3)
    most = []
    real = WindowJobs.submit

    def submit(self, *args):
        real(self, *args)
        most.append(self.pending)

    monkeypatch.setattr(WindowJobs, "submit", submit)
    _, sink = run(msgs, True, 1000.0)
    assert outputs(sink) == inline
    assert max(most) == 3 and len(most) >= 7


def test_with_a_lag_the_results_come_at_data_times_reproducibly(msgs):
    # every event's position and every status snapshot the same in two runs: the lag makes
    # where a window's estimate lands depend on the data, not on the worker's speed
    def trace(sink: Collect) -> list[object]:
        return [
            (type(e).__name__, e.status["counts"] if isinstance(e, StatusEvent) else None)
            for e in sink.events
        ]

    _, a = run(msgs, True, 2.0)
    _, b = run(msgs, True, 2.0)
    assert trace(a) == trace(b)
    # a sliding window's estimate comes once the data passed its end by the lag (2 s), not
    # before and without waiting much longer (blocks of 0.125 s, the flight state in step),
    # or at the end of the data, where finish() takes the rest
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


# ------------------------------------------------------------------ the jobs themselves
def echo(context, v):
    return context, v


def sleepy(context, v, s):
    time.sleep(s)
    return v


def fail(context):
    raise RuntimeError("a bug in the job")


def blas(context):
    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def worker_pid(context):
    return os.getpid()


def started(context: object = "ctx", lag_ns: int | None = None, workers: int = 1) -> WindowJobs:
    jobs: WindowJobs = WindowJobs(workers, lag_ns=lag_ns, context=context)
    jobs.start(wait=True)
    assert jobs.error == "", jobs.error
    return jobs


def test_jobs_are_taken_in_order_with_the_context_and_an_error_comes_out_where_taken():
    jobs = started()
    jobs.submit("a", 10, sleepy, 1, 0.3)
    jobs.submit("b", 20, echo, 2)
    time.sleep(0.1)
    assert list(jobs.take(None)) == []  # the first is not done: the second waits behind it
    assert list(jobs.take(None, all_=True)) == [("a", 1), ("b", ("ctx", 2))]
    assert jobs.in_worker == 2
    jobs.submit("c", 30, fail)
    with pytest.raises(RuntimeError, match="a bug in the job"):
        list(jobs.take(None, all_=True))
    # the worker runs its numerics with one BLAS thread, whatever the process default
    jobs.submit("d", 40, blas)
    assert list(jobs.take(None, all_=True)) == [("d", 1)]
    jobs.close()


def test_a_lag_takes_a_result_only_once_the_data_reach_it():
    jobs = started(lag_ns=5)
    jobs.submit("a", 10, echo, 1)
    time.sleep(0.3)
    assert list(jobs.take(14)) == [] and jobs.pending == 1
    assert list(jobs.take(15)) == [("a", ("ctx", 1))] and jobs.pending == 0
    jobs.close()
    inline: WindowJobs = WindowJobs(0, lag_ns=5)
    inline.submit("a", 10, echo, 1)
    assert list(inline.take(None)) == [("a", (None, 1))]  # inline: applied at once
    with pytest.raises(ValueError, match="lag_ns"):
        WindowJobs(lag_ns=-1)
    with pytest.raises(ValueError, match="workers"):
        WindowJobs(-1)


def test_a_worker_killed_under_its_jobs_loses_none_of_them():
    jobs = started()
    jobs.submit("pid", 0, worker_pid)
    ((_, pid),) = jobs.take(None, all_=True)
    assert pid != os.getpid()
    jobs.submit("a", 10, sleepy, 1, 2.0)
    jobs.submit("b", 20, echo, 2)
    time.sleep(0.3)
    os.kill(pid, signal.SIGKILL)
    assert list(jobs.take(None, all_=True)) == [("a", 1), ("b", ("ctx", 2))]  # again, inline
    assert jobs.fallbacks == 2 and "WorkerLost" in jobs.error
    jobs.submit("c", 30, echo, 3)  # and inline from then on
    assert list(jobs.take(None)) == [("c", ("ctx", 3))] and jobs.in_worker == 3
    jobs.close()


def pid_after(context, s):
    time.sleep(s)
    return os.getpid()


class SlowToLoad:
    """A context whose unpickling takes 30 s in the worker: a worker still starting."""

    def __reduce__(self):
        return (time.sleep, (30.0,))


def test_close_stops_a_worker_still_starting_at_once():
    # a monitor stopped right after it started must not wait for its worker's imports
    jobs: WindowJobs = WindowJobs(1, context=SlowToLoad())
    jobs.start()
    (worker,) = jobs._workers
    time.sleep(0.5)
    assert worker.proc.poll() is None and not worker.ready.done()  # still loading
    t0 = time.monotonic()
    jobs.close()
    assert worker.proc.poll() is not None  # ended, not left behind
    assert time.monotonic() - t0 < 3.0  # a kill takes milliseconds; waiting, 5 s or more
    assert jobs.workers == 0


def test_a_backlog_starts_another_worker_and_both_take_windows():
    jobs = started(workers=2)
    for k in range(3):  # the first busy, two queued behind it: a backlog
        jobs.submit(k, k, pid_after, 0.4)
    assert jobs.workers == 2
    deadline = time.monotonic() + 30
    while len(jobs._ready()) < 2:  # the second one importing
        assert time.monotonic() < deadline
        time.sleep(0.05)
    for k in range(3, 9):
        jobs.submit(k, k, pid_after, 0.2)
    got = list(jobs.take(None, all_=True))
    assert [k for k, _ in got] == list(range(9))  # in submission order, whoever ran them
    assert len({pid for _, pid in got}) == 2 and os.getpid() not in {pid for _, pid in got}
    assert jobs.workers == 2  # never more than the 2 allowed
    jobs.close()


def test_where_no_process_can_start_the_windows_go_inline(monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError("no more processes")

    monkeypatch.setattr(window_jobs.subprocess, "Popen", refuse)
    jobs: WindowJobs = WindowJobs(None, context="ctx")
    jobs.start(wait=True)
    jobs.submit("a", 10, echo, 1)
    assert list(jobs.take(None)) == [("a", ("ctx", 1))]
    assert "no more processes" in jobs.error and jobs.in_worker == 0
