"""The sequence tracker's verdicts and counters, case by case."""

from flutterwatch.service.sources.sequence import SequenceTracker


def run(pairs):
    t = SequenceTracker(retired_runs=2)
    return [(c.verdict, c.missing) for c in (t.check(r, s) for r, s in pairs)], t.stats()


def test_consecutive():
    verdicts, st = run([("a", 0), ("a", 1), ("a", 2)])
    assert verdicts == [("first", 0), ("ok", 0), ("ok", 0)]
    assert (st.seen, st.gaps, st.run_id, st.last_seq) == (3, 0, "a", 2)


def test_gap_duplicate_late():
    verdicts, st = run([("a", 5), ("a", 9), ("a", 9), ("a", 7), ("a", 10)])
    assert verdicts == [("first", 0), ("gap", 3), ("duplicate", 0), ("late", 0), ("ok", 0)]
    assert (st.gaps, st.missing, st.duplicates, st.late) == (1, 3, 1, 1)


def test_restart_and_stale_runs():
    verdicts, st = run([("a", 0), ("b", 0), ("a", 1), ("c", 3), ("d", 0), ("a", 2)])
    # "a" is retired by "b"; after "c" and "d" only the last 2 retired ids are kept ("b", "c"),
    # so "a" reappearing counts as a new run
    assert verdicts == [
        ("first", 0),
        ("restart", 0),
        ("stale", 0),
        ("restart", 0),
        ("restart", 0),
        ("restart", 0),
    ]
    assert (st.restarts, st.stale, st.run_id) == (4, 1, "a")


# --------------------------------------------------------------------------- StreamGuard
from flutterwatch.service.sources.sequence import StreamGuard  # noqa: E402 (its section)

DT = 125_000_000  # a block of 0.125 s [ns]: data time and receive time advance alike


def feed(guard, values):
    """values: (run, seq, data time, receive time, label); returns [(label, verdict, missing)]."""
    out = []
    for run, seq, t, rx, label in values:
        for item, check in guard.admit(run, seq, t, rx, label, span_ns=DT):
            out.append((item, check.verdict, check.missing))
    return out


def real(run, n, start=0, t0=0, rx0=0, every=1):
    return [
        (run, start + k, t0 + (start + k) * DT, rx0 + k * DT * every, f"{run}{start + k}")
        for k in range(n)
    ]


def test_guard_delivers_a_normal_stream_at_once():
    g = StreamGuard()
    got = feed(g, real("a", 50))
    assert [x[0] for x in got] == [f"a{k}" for k in range(50)]
    assert [x[1] for x in got] == ["first"] + ["ok"] * 49
    assert g.stats().held == 0


def test_one_forged_new_run_or_jump_or_time_cuts_nothing_off():
    values = real("a", 100)
    forged = [
        ("x", 0, 51 * DT, 50 * DT + 1, "forged-run"),  # a new run id
        ("a", 10**9, 51 * DT, 50 * DT + 2, "forged-seq"),  # the real run, seq far ahead
        ("a", 51, 9 * 10**18, 50 * DT + 3, "forged-time"),
    ]  # the next seq, absurd time
    g = StreamGuard()
    got = feed(g, values[:51] + forged + values[51:])
    assert [x[0] for x in got] == [f"a{k}" for k in range(100)]  # every real value, in order
    assert all(v in ("first", "ok") for _, v, _ in got)
    st = g.stats()
    assert st.confirmed_restarts == st.confirmed_jumps == 0
    assert st.unconfirmed == 1 and st.held == 2  # the forged time was overtaken by the real a51
    assert g.tracker.stats().run_id == "a" and g.tracker.stats().last_seq == 99


def test_a_forged_stream_interleaved_with_the_real_one_is_never_believed():
    # 10 consecutive forged values (new run, plausible times) between every two real ones
    values = []
    for k in range(80):
        values.append(("a", k, k * DT, k * DT, f"a{k}"))
        values += [("x", 10 * k + j, k * DT + j, k * DT + 1 + j, "forged") for j in range(10)]
    g = StreamGuard()
    got = feed(g, values)
    assert [x[0] for x in got] == [f"a{k}" for k in range(80)]
    assert g.stats().suspect >= 1 and g.stats().confirmed_restarts == 0


def test_a_real_restart_is_believed_after_the_confirmation_time_with_nothing_lost():
    g = StreamGuard(confirm_values=3, confirm_intervals=4)  # 4 x 0.125 s
    old = real("a", 20)
    new = real("b", 20, t0=30 * DT, rx0=25 * DT)  # restarted 5 blocks later, new run
    got = feed(g, old + new)
    labels = [x[0] for x in got]
    assert labels == [f"a{k}" for k in range(20)] + [f"b{k}" for k in range(20)]
    verdicts = [x[1] for x in got]
    assert verdicts[20] == "restart" and verdicts[21:] == ["ok"] * 19
    assert g.stats().confirmed_restarts == 1
    # believed once 0.5 s of receive time passed: the b values 0..4 were held, then released
    # together with b4 (receive time 4 * 0.125 s = 0.5 s after b0)
    per_admit = [len(g2) for g2 in _per_admit(StreamGuard(), old + new)]
    assert per_admit[20:24] == [0, 0, 0, 0] and per_admit[24] == 5


def _per_admit(g, values):
    return [g.admit(run, seq, t, rx, label, span_ns=DT) for run, seq, t, rx, label in values]


def test_a_real_gap_is_believed_and_counted_and_a_late_value_closes_it():
    g = StreamGuard()
    values = real("a", 10) + real("a", 30, start=15, rx0=10 * DT)
    got = feed(g, values)
    assert [x[0] for x in got] == [f"a{k}" for k in range(10)] + [f"a{k}" for k in range(15, 45)]
    gap = [x for x in got if x[1] == "gap"]
    assert gap == [("a15", "gap", 5)]
    g = StreamGuard()
    values = (
        real("a", 10)
        + [real("a", 1, start=11, rx0=10 * DT)[0], real("a", 1, start=10, rx0=10 * DT + 1)[0]]
        + real("a", 5, start=12, rx0=11 * DT)
    )
    got = feed(g, values)
    assert [x[0] for x in got] == [f"a{k}" for k in range(17)]  # a10 arrived late: no gap
    assert all(v in ("first", "ok") for _, v, _ in got)


def test_the_guard_is_bounded():
    g = StreamGuard(max_chains=2, max_held=5)
    values = real("a", 5) + [(f"x{k}", j, 6 * DT, 6 * DT, "f") for k in range(4) for j in range(8)]
    feed(g, values + real("a", 5, start=5, rx0=5 * DT))
    st = g.stats()
    assert st.held <= 2 * 5 and st.unconfirmed == 4 * 8 - st.held


def test_poll_confirms_on_the_clock_and_flush_delivers_only_uninterrupted_chains():
    g = StreamGuard()
    feed(g, real("a", 10))
    restart = real("b", 3, t0=20 * DT, rx0=10 * DT)  # three values, 0.25 s: not yet confirmed
    assert feed(g, restart) == []
    assert g.poll(12 * DT) == []  # 2 intervals after b0
    assert [x[0] for x in g.poll(14 * DT)] == ["b0", "b1", "b2"]  # 4 intervals: believed
    # at the end of the data: a chain nobody interrupted is delivered, a suspect one dropped
    g = StreamGuard()
    feed(g, real("a", 10))
    feed(g, [("x", 0, 10 * DT, 9 * DT + 1, "x0")])  # interleaved with the real a9.. a10
    feed(g, real("a", 1, start=10, rx0=10 * DT))
    feed(g, real("b", 2, t0=30 * DT, rx0=11 * DT))
    assert [x[0] for x in g.flush()] == ["b0", "b1"]
    assert g.stats().unconfirmed == 1 and g.stats().held == 0


def test_the_confirmation_window_follows_the_stream_rate():
    # a stream 25x faster (a sped-up simulation): a gap is believed after 4 of its intervals
    fast = DT // 25
    values = [("a", k, k * DT, k * fast, f"a{k}") for k in range(20)]
    values += [("a", k, k * DT, k * fast, f"a{k}") for k in range(25, 30)]
    got = _per_admit(StreamGuard(), values)
    assert [len(x) for x in got[20:25]] == [0, 0, 0, 0, 5]
