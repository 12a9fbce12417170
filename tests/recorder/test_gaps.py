"""Sequence-gap detection (pure core): in order, gaps, restart at 1, last will at 0, late and duplicate arrivals."""

from recorder.gaps import Gap, GapTracker

S = "fgc/rig1/scheduler"


def feed(t: GapTracker, seqs, now=0):
    out = []
    for s in seqs:
        out += t.observe(S, s, now)
    return out


def test_in_order_has_no_gap_and_first_sight_sets_the_baseline():
    t = GapTracker(grace_ms=0)
    assert feed(t, [7, 8, 9, 10]) == []  # a source first seen at 7: what came before predates the store
    assert t.expire(1) == [] and t.last(S) == 10


def test_a_skip_is_reported_once_the_grace_runs_out():
    t = GapTracker(grace_ms=1000)
    assert feed(t, [1, 2, 5], now=100) == []
    assert t.expire(1099) == []
    assert t.next_deadline() == 1100
    assert t.expire(1100) == [Gap(S, expected=3, received=5, missing=2, detected_ms=1100)]
    assert t.expire(5000) == [] and t.pending() == 0


def test_a_late_arrival_within_the_grace_fills_the_hole():
    t = GapTracker(grace_ms=1000)
    feed(t, [1, 2, 6, 3, 5], now=0)
    assert t.expire(2000) == [Gap(S, 4, 6, 1, 2000)]
    assert t.stats.late == 2


def test_all_late_arrivals_leave_no_gap():
    t = GapTracker(grace_ms=500)
    feed(t, [1, 4, 2, 3, 5])
    assert t.expire(10_000) == []


def test_restart_at_1_is_not_a_gap_and_closes_what_the_old_life_owed():
    t = GapTracker(grace_ms=60_000)
    feed(t, [1, 2, 3, 4, 5, 6, 7, 9], now=10)
    gaps = t.observe(S, 1, 20)  # restarted: 8 can no longer come in order
    assert gaps == [Gap(S, 8, 9, 1, 20)]
    assert feed(t, [2, 3]) == [] and t.expire(10**9) == []
    assert t.stats.restarts == 1 and t.last(S) == 3


def test_last_will_at_0_is_outside_the_count():
    t = GapTracker(grace_ms=0)
    feed(t, [1, 2, 3, 0, 4])
    assert t.expire(1) == [] and t.stats.wills == 1 and t.last(S) == 4


def test_duplicates_and_stale_numbers_change_nothing():
    t = GapTracker(grace_ms=0)
    feed(t, [1, 2, 3, 3, 2])
    assert t.expire(1) == [] and t.stats.stale == 2 and t.last(S) == 3


def test_sources_are_independent_and_the_state_resumes_from_initial():
    t = GapTracker(grace_ms=0, initial={S: 41})
    t.observe(S, 43, 0)
    t.observe("fgc/rig1/other", 1, 0)
    t.observe("fgc/rig1/other", 2, 0)
    assert t.expire(0) == [Gap(S, 42, 43, 1, 0)]


def test_clone_is_independent():
    t = GapTracker(grace_ms=0)
    t.observe(S, 1, 0)
    c = t.clone()
    c.observe(S, 5, 0)
    assert t.last(S) == 1 and t.pending() == 0 and c.pending() == 1


def test_a_clone_changed_every_way_leaves_the_original_as_it_was():
    t = GapTracker(grace_ms=1000, max_sources=16)
    feed(t, [1, 2, 10, 20])  # holes 3-9 and 11-19
    t.observe("fgc/rig1/other", 4, 0)
    c = t.clone()
    feed(c, [5, 15, 1, 2, 9])  # fill into both holes, a restart, a new hole
    c.observe("fgc/rig1/other", 5, 0)
    for i in range(20):
        c.observe(f"fgc/rig1/fake{i}", 1, 0)  # evicts S and other from the clone
    c.expire(10_000)
    assert t.last(S) == 20 and t.last("fgc/rig1/other") == 4 and len(t) == 2 and t.take_evicted() == set()
    assert t.stats.late == 0 and t.stats.restarts == 0
    assert sorted(t.expire(1000), key=lambda g: g.expected) == [Gap(S, 3, 10, 7, 1000), Gap(S, 11, 20, 9, 1000)]


def test_a_hole_split_by_a_late_number_reports_both_parts():
    t = GapTracker(grace_ms=100)
    feed(t, [1, 10, 5])
    assert sorted(t.expire(100), key=lambda g: g.expected) == [Gap(S, 2, 10, 3, 100), Gap(S, 6, 10, 4, 100)]


def test_sources_and_holes_are_bounded():
    from recorder.gaps import MAX_HOLES

    t = GapTracker(grace_ms=1000, max_sources=16)
    for i in range(100):  # clients inventing source names
        t.observe(f"fgc/rig1/fake{i}", 1, 0)
    assert len(t) == 16
    evicted = t.take_evicted()
    assert len(evicted) == 84 and "fgc/rig1/fake0" in evicted and "fgc/rig1/fake99" not in evicted
    assert t.take_evicted() == set()
    t.observe("fgc/rig1/a", 1, 0)
    t.observe("fgc/rig1/a", 3, 0)  # a hole of one
    out = []
    for i in range(16):
        out += t.observe(f"fgc/rig1/b{i}", 1, 0)  # pushes a out: its open hole is reported at once
    assert t.last("fgc/rig1/a") is None
    assert [(g.source, g.expected, g.missing) for g in out] == [("fgc/rig1/a", 2, 1)]
    s = GapTracker(grace_ms=10_000)
    gaps = []
    for seq in range(1, 2 * (MAX_HOLES + 10), 2):  # every other number missing
        gaps += s.observe("fgc/rig1/odd", seq, 0)
    assert s.pending() == MAX_HOLES and len(gaps) >= 9
