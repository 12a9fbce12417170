"""The retention plan, pure: what may be deleted now, within the bounds that keep it from wiping the archive
(age against the newest capture, an hourly cap, the newest minutes kept from the floor, the may-delete seam)."""

from __future__ import annotations

from recorder.retention_policy import (
    DAY_MS,
    MINUTE_MS,
    Candidate,
    DeletionBudget,
    RetentionSettings,
    everything_deletable,
    plan_images,
    reference_ms,
)

NOW = 1_800_000_000_000


def image(i: int, unix_ms: int, size: int = 100) -> Candidate:
    return Candidate(f"cam0/{unix_ms}.jxl", "cam0", f"c{i}", unix_ms, size, None, f"e{i}")


def archive(*ages_ms: int) -> list[Candidate]:
    """Images taken ages_ms before NOW, oldest first (how the shell reads the catalog)."""
    return [image(i, NOW - age) for i, age in enumerate(sorted(ages_ms, reverse=True))]


def plan(files, *, now=NOW, free=10**12, allowed=10**6, may_delete=everything_deletable, **settings):
    s = RetentionSettings(**settings)
    newest = max((f.unix_ms for f in files), default=None)
    return plan_images(
        s, now_ms=now, newest_ms=newest, free_bytes=free, oldest_first=iter(files), allowed=allowed,
        may_delete=may_delete,
    )  # fmt: skip


def test_age_counts_back_from_the_newest_capture_so_a_forward_clock_step_deletes_nothing():
    files = archive(10 * DAY_MS, 5 * DAY_MS, 3 * DAY_MS, 1 * DAY_MS)
    # the same archive, with the clock stepped a year ahead (or the rig switched on after a year):
    # measured from the newest capture, only the images older than 7 days before it go
    p = plan(files, now=NOW + 365 * DAY_MS, image_max_age_days=7)
    assert [c.capture_id for c in p.due] == ["c0"]
    assert p.reference_ms == NOW - 1 * DAY_MS
    assert p.due[0].reason == "max_age" and p.due[0].age_s == 9 * 86400
    assert plan(files, image_max_age_days=7).due == p.due  # the clock as it should be: the same


def test_a_capture_stamped_in_the_future_does_not_move_the_reference_past_now():
    assert reference_ms(NOW, NOW + 30 * DAY_MS) == NOW
    assert reference_ms(NOW, None) == NOW
    files = [*archive(8 * DAY_MS, 6 * DAY_MS), image(9, NOW + 30 * DAY_MS)]
    assert [c.capture_id for c in plan(files, image_max_age_days=7).due] == ["c0"]


def test_a_backward_clock_step_makes_nothing_old():
    files = archive(3 * DAY_MS, 2 * DAY_MS)
    assert plan(files, now=NOW - 10 * DAY_MS, image_max_age_days=1).due == []


def test_the_floor_deletes_oldest_first_until_it_is_met_and_never_the_newest_minutes():
    files = archive(300 * MINUTE_MS, 200 * MINUTE_MS, 90 * MINUTE_MS, 30 * MINUTE_MS, 1 * MINUTE_MS)
    met = plan(files, free=900, min_free_bytes=1000, floor_keeps_newest_min=60)  # 100 short: one image
    assert [c.capture_id for c in met.due] == ["c0"] and met.due[0].reason == "min_free"
    assert met.floor_blocked is None
    # a disk that stays full: everything older than the newest capture's last 60 minutes, then it says why
    full = plan(files, free=-(10**6), min_free_bytes=1000, floor_keeps_newest_min=60)
    assert [c.capture_id for c in full.due] == ["c0", "c1", "c2"]  # 299, 199 and 89 min before the newest
    assert "newest 60 minutes" in (full.floor_blocked or "")


def test_age_deletions_count_towards_the_floor():
    files = archive(10 * DAY_MS, 9 * DAY_MS, 2 * DAY_MS)
    p = plan(files, free=850, min_free_bytes=1000, image_max_age_days=5, floor_keeps_newest_min=0)
    assert [(c.capture_id, c.reason) for c in p.due] == [("c0", "max_age"), ("c1", "max_age")]
    assert p.floor_blocked is None


def test_the_hourly_budget_caps_a_plan_and_says_so_when_the_floor_needs_more():
    files = archive(*(d * DAY_MS for d in range(30, 10, -1)))
    capped = plan(files, allowed=3, image_max_age_days=1)
    assert len(capped.due) == 3 and capped.capped
    assert capped.floor_blocked is None  # no floor: an age backlog just waits for the next hour
    floor = plan(files, allowed=3, free=0, min_free_bytes=10**6, floor_keeps_newest_min=0)
    assert len(floor.due) == 3 and "cap of 20000 deletions an hour" in (floor.floor_blocked or "")
    assert plan(files, allowed=0, image_max_age_days=1).due == []


def test_the_step_bound_is_not_a_blocked_floor_the_next_step_goes_on():
    files = archive(*(d * DAY_MS for d in range(30, 10, -1)))
    p = plan(files, free=0, min_free_bytes=10**6, files_per_step=5, floor_keeps_newest_min=0)
    assert len(p.due) == 5 and not p.capped and p.floor_blocked is None


def test_nothing_left_to_delete_is_said():
    p = plan([], free=0, min_free_bytes=1000)
    assert p.due == [] and p.floor_blocked == "no catalogued image is left to delete"


def test_the_may_delete_seam_skips_what_it_refuses_and_the_plan_goes_on_past_it():
    files = archive(10 * DAY_MS, 9 * DAY_MS, 8 * DAY_MS, 7 * DAY_MS, 1 * DAY_MS)
    confirmed = {"c1", "c3"}  # e.g. confirmed uploaded off the rig
    asked: list[str] = []

    def uploaded(c: Candidate) -> bool:
        asked.append(c.capture_id)
        return c.capture_id in confirmed

    p = plan(files, image_max_age_days=2, may_delete=uploaded)
    assert [c.capture_id for c in p.due] == ["c1", "c3"] and p.refused == 2
    assert asked == ["c0", "c1", "c2", "c3"]  # oldest first, and never the ones not due
    # the free-space floor is not gated: a rig whose link stays down still protects its disk
    floor = plan(files, free=0, min_free_bytes=10**6, floor_keeps_newest_min=0, may_delete=uploaded)
    assert [c.capture_id for c in floor.due] == ["c0", "c1", "c2", "c3", "c4"]
    assert {c.reason for c in floor.due} == {"min_free"} and floor.refused == 0


def test_everything_is_deletable_by_default():
    assert everything_deletable(image(0, NOW))
    files = archive(10 * DAY_MS, 9 * DAY_MS, 1 * DAY_MS)
    assert [c.capture_id for c in plan(files, image_max_age_days=2).due] == ["c0", "c1"]


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_the_budget_is_a_rolling_hour_on_a_monotonic_clock():
    clock = Clock()
    b = DeletionBudget(100, clock)
    b.spend(60)
    clock.t += 30 * 60
    b.spend(40)
    assert b.left() == 0
    clock.t += 30 * 60 + 60  # the first 60 are more than an hour old now
    assert b.left() == 60
    clock.t += 30 * 60
    assert b.left() == 100
