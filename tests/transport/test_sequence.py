"""The sequence tracker's verdicts and counters, case by case."""

from service.sources.sequence import SequenceTracker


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
