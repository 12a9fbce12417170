"""The pure scheduling core: order, de-duplication, exponential backoff."""

from encoder_worker.backlog import Backlog


def test_fifo_among_due_entries_and_no_duplicates():
    b = Backlog(1.0, 8.0)
    assert b.add("a", 0.0) and b.add("b", 0.0)
    assert not b.add("a", 0.0)
    assert b.pop(0.0) == "a"
    assert not b.add("a", 0.0)  # busy counts as queued
    assert b.pop(0.0) == "b"
    assert b.pop(0.0) is None
    b.done("a")
    assert b.add("a", 1.0)


def test_backoff_doubles_up_to_the_cap_and_resets_on_success():
    b = Backlog(1.0, 5.0)
    b.add("a", 0.0)
    delays = []
    now = 0.0
    for _ in range(5):
        assert b.pop(now) == "a"
        d = b.failed("a", now)
        delays.append(d)
        assert b.pop(now + d - 0.01) is None  # not before its time
        assert b.next_due() == now + d
        now += d
    assert delays == [1.0, 2.0, 4.0, 5.0, 5.0]
    assert b.pop(now) == "a"
    b.done("a")
    assert b.failures("a") == 0 and len(b) == 0


def test_a_failing_entry_does_not_block_others():
    b = Backlog(10.0, 10.0)
    b.add("bad", 0.0)
    b.add("good", 0.0)
    assert b.pop(0.0) == "bad"
    b.failed("bad", 0.0)
    assert b.pop(0.0) == "good"
