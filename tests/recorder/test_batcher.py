"""Batching policy (pure core): commit when idle, when full, or when the oldest message waited batch_ms."""

from recorder.batcher import Batcher


def test_empty_batch_is_never_due():
    assert not Batcher(10, 100).due(10_000, more_waiting=False)


def test_due_as_soon_as_nothing_more_is_waiting():
    b = Batcher(10, 100)
    b.add(0)
    assert b.due(0, more_waiting=False)


def test_not_due_while_more_arrive_until_full():
    b = Batcher(3, 1000)
    for t in range(2):
        b.add(t)
        assert not b.due(t, more_waiting=True)
    b.add(2)
    assert b.due(2, more_waiting=True)


def test_due_when_the_oldest_waited_batch_ms():
    b = Batcher(1000, 200)
    b.add(50)
    b.add(100)
    assert not b.due(249, more_waiting=True)
    assert b.due(250, more_waiting=True)


def test_reset_starts_a_new_age():
    b = Batcher(1000, 200)
    b.add(0)
    b.reset()
    b.add(500)
    assert b.size == 1 and not b.due(600, more_waiting=True)
