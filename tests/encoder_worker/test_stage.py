"""The writer stage: one job at a time, in order, the caller one job ahead at most, drained on close."""

from __future__ import annotations

import threading

import pytest

from encoder_worker.stage import Stage


def test_jobs_run_in_order_one_at_a_time_and_the_caller_waits_for_the_one_in_hand():
    release = threading.Event()
    ran: list[int] = []

    def run(job: int) -> None:
        if job == 0:
            release.wait(10)
        ran.append(job)

    stage: Stage[int] = Stage(run, "test")
    stage.start()
    try:
        stage.submit(0)  # taken at once: the caller goes on while it runs
        second = threading.Thread(target=stage.submit, args=(1,))
        second.start()
        second.join(0.3)
        assert second.is_alive(), "a second job was accepted while the first was still in hand"
        assert stage.busy and ran == []
        release.set()
        second.join(10)
        assert not second.is_alive()
        for job in range(2, 6):
            stage.submit(job)
        assert stage.wait_idle(10)
        assert ran == [0, 1, 2, 3, 4, 5]
    finally:
        release.set()
        assert stage.close(10)


def test_close_finishes_the_job_in_hand_then_refuses_more():
    started, release = threading.Event(), threading.Event()
    ran: list[str] = []

    def run(job: str) -> None:
        started.set()
        release.wait(10)
        ran.append(job)

    stage: Stage[str] = Stage(run, "test")
    stage.start()
    stage.submit("last")
    assert started.wait(10)
    assert not stage.close(0.2), "closed while a job was still running"
    release.set()
    assert stage.close(10)
    assert ran == ["last"]
    with pytest.raises(RuntimeError):
        stage.submit("late")


def test_a_failing_job_is_logged_and_the_stage_goes_on(caplog):
    ran: list[int] = []

    def run(job: int) -> None:
        if job == 1:
            raise ValueError("boom")
        ran.append(job)

    stage: Stage[int] = Stage(run, "test")
    stage.start()
    try:
        for job in range(3):
            stage.submit(job)
        assert stage.wait_idle(10)
    finally:
        assert stage.close(10)
    assert ran == [0, 2]
    assert "boom" in caplog.text


def test_close_without_start_returns_at_once():
    assert Stage(lambda job: None, "test").close(0.1)
