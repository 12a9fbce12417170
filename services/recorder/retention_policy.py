"""Pure: which catalogued images retention may delete now, and why it cannot meet the free-space floor.

No I/O and no clock of its own: the shell (retention.py) hands it the catalog's present files oldest
first, the disk's free bytes, the time and what the hourly budget still allows. The bounds that keep
retention from wiping the archive live here, each unit-tested:

* age is measured against `min(now, newest catalogued capture)`, so a forward clock step, or a rig
  switched on again after weeks, makes nothing "old" that was not old when the last image came;
* at most `max_deletions_per_hour` deletions in any rolling hour (DeletionBudget), whatever is due;
* the free-space floor never deletes the newest `floor_keeps_newest_min` minutes of captures;
* `may_delete` (the seam for "only images confirmed off the rig"): an image it refuses is not deleted
  for its age; the free-space floor is not gated by it (a rig whose link stays down still protects its
  disk; the uplink reports each image that left unsent).

When the floor cannot be met by the deletions these bounds allow, the plan says why (`floor_blocked`),
and the shell reports `output.disk_full` instead of deleting more.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

from pydantic import Field, field_validator

from fgc_common.config import Section
from fgc_common.registry import EventType

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

DAY_MS = 86_400_000
MINUTE_MS = 60_000
HOUR_S = 3600.0


class RetentionSettings(Section):
    image_max_age_days: float = Field(
        0.0,
        ge=0,
        description="delete images older than this, counted back from the newest capture (or now, if that is "
        "earlier); 0 = no age limit",
    )
    min_free_bytes: int = Field(0, ge=0, description="delete the oldest images while the output disk has less free")
    floor_keeps_newest_min: float = Field(
        60.0,
        ge=0,
        description="the free-space floor never deletes the captures of the last this many minutes (before the "
        "newest one); when only those are left, output.disk_full is reported instead",
    )
    max_deletions_per_hour: int = Field(
        20_000,
        ge=1,
        description="most images deleted in any rolling hour, for age and floor together; keep it above the rig's "
        "capture rate (4 cameras at one capture a second make 14 400 an hour)",
    )
    check_s: float = Field(30.0, gt=0, le=86400, description="how often retention looks")
    files_per_step: int = Field(50, ge=1, le=10_000, description="most images deleted in one step")
    rows_per_step: int = Field(5000, ge=100, le=1_000_000, description="most event rows pruned in one step")
    events_keep_days: dict[str, float] = Field(
        default_factory=lambda: {str(EventType.MOTOR_TELEMETRY): 7.0},
        description="event type -> days kept; types not listed (captures, errors, ...) are kept",
    )
    rejected_keep_days: float = Field(30.0, ge=0, description="days a rejected message is kept; 0 = forever")
    rejected_max_bytes: int = Field(
        16 * 1024 * 1024,
        ge=64 * 1024,
        description="most bytes the rejected table holds (each row: a prefix of the input, its sha256 and the "
        "reason); beyond it the oldest rows go",
    )
    gaps_keep_days: float = Field(90.0, ge=0, description="days a gap row is kept; 0 = forever")
    deleted_files_keep_days: float = Field(
        90.0, ge=0, description="days the catalog remembers a file retention deleted; 0 = forever"
    )

    @field_validator("events_keep_days")
    @classmethod
    def _known_types(cls, v: dict[str, float]) -> dict[str, float]:
        from fgc_common.registry import BY_TYPE

        unknown = sorted(set(v) - set(BY_TYPE))
        if unknown:
            raise ValueError(f"unknown event type(s) {unknown}; known: {sorted(BY_TYPE)}")
        if any(days < 0 for days in v.values()):
            raise ValueError("days must be >= 0 (0 = kept)")
        return v


@dataclass(frozen=True)
class Candidate:
    """A catalogued image (a `files` row in state present), and, once planned, why it is deleted."""

    path: str  # <label>/<name>.jxl
    label: str
    capture_id: str
    unix_ms: int
    bytes: int
    sha256: str | None
    event_id: str
    reason: str = ""  # max_age | min_free, set by the plan
    age_s: float = 0.0  # against the reference time (min(now, newest capture))


# The seam for "only images confirmed uploaded off the rig may be deleted": retention asks it about
# each candidate, oldest first, and skips one it refuses (the rest of the plan goes on past it).
MayDelete = Callable[[Candidate], bool]


def everything_deletable(_candidate: Candidate) -> bool:
    """The default policy: no uplink, every catalogued image may be deleted."""
    return True


@dataclass(frozen=True)
class ImagePlan:
    due: list[Candidate]
    reference_ms: int
    # why the floor cannot be met by what may be deleted now (None: met, or no floor, or the step's
    # files_per_step bound stopped it and the next step goes on)
    floor_blocked: str | None = None
    refused: int = 0  # candidates may_delete refused
    capped: bool = False  # the hourly budget stopped the plan


def reference_ms(now_ms: int, newest_ms: int | None) -> int:
    """The instant ages are measured from: the newest capture, unless that lies past now (a bad clock)."""
    return now_ms if newest_ms is None else min(now_ms, newest_ms)


def plan_images(
    s: RetentionSettings,
    *,
    now_ms: int,
    newest_ms: int | None,
    free_bytes: int,
    oldest_first: Iterable[Candidate],
    allowed: int,
    may_delete: MayDelete = everything_deletable,
) -> ImagePlan:
    """The images to delete now: at most min(files_per_step, allowed), oldest first.

    `oldest_first`: the catalog's present files by (unix_ms, path), read lazily (the plan stops at the
    first file that is due for neither reason). `allowed`: what the hourly budget has left."""
    ref = reference_ms(now_ms, newest_ms)
    age_cutoff = ref - int(s.image_max_age_days * DAY_MS) if s.image_max_age_days > 0 else None
    keep_ms = int(s.floor_keeps_newest_min * MINUTE_MS)
    floor_cutoff = ref - keep_ms  # this or younger: never for the floor (0: the newest capture may go too)
    missing = s.min_free_bytes - free_bytes if s.min_free_bytes > 0 else 0
    limit = min(s.files_per_step, max(0, allowed))
    due: list[Candidate] = []
    refused = 0
    capped = step_full = protected = False
    for c in oldest_first:
        aged = age_cutoff is not None and c.unix_ms < age_cutoff
        for_floor = missing > 0 and (c.unix_ms < floor_cutoff or keep_ms == 0)
        if not aged and not for_floor:
            protected = missing > 0  # the floor is short and only the newest minutes are left
            break
        if len(due) >= limit:
            capped = limit < s.files_per_step
            step_full = not capped
            break
        if may_delete(c):
            due.append(_planned(c, "max_age" if aged else "min_free", ref))
        elif for_floor:  # the floor protects the disk even when the image is not off the rig yet
            due.append(_planned(c, "min_free", ref))
        else:
            refused += 1
            continue
        missing -= max(c.bytes, 1)
    blocked = None
    if missing > 0 and not step_full:
        why = []
        if capped:
            why.append(f"the cap of {s.max_deletions_per_hour} deletions an hour is reached")
        if refused:
            why.append(f"{refused} older images may not be deleted yet (not confirmed off the rig)")
        if protected:
            keep = s.floor_keeps_newest_min
            why.append(f"only the newest {keep:g} minutes of captures are left, which the floor keeps")
        blocked = "; ".join(why) or "no catalogued image is left to delete"
    return ImagePlan(due, ref, blocked, refused, capped)


def _planned(c: Candidate, reason: str, ref: int) -> Candidate:
    return replace(c, reason=reason, age_s=max(0.0, (ref - c.unix_ms) / 1000))


class DeletionBudget:
    """At most `per_hour` deletions in any rolling hour, counted in minute buckets on a monotonic clock
    (a wall-clock step neither refills nor freezes it). A restart is seeded with the deletions the
    catalog recorded in the last hour, so a crash loop cannot reset it."""

    def __init__(self, per_hour: int, monotonic: Callable[[], float]):
        self.per_hour = per_hour
        self.monotonic = monotonic
        self._buckets: deque[tuple[int, int]] = deque()  # (minute, deletions)
        self._used = 0

    def _minute(self) -> int:
        return int(self.monotonic() // 60)

    def _expire(self) -> None:
        oldest = self._minute() - 59  # the bucket of 60 minutes ago is out
        while self._buckets and self._buckets[0][0] < oldest:
            self._used -= self._buckets.popleft()[1]

    def left(self) -> int:
        self._expire()
        return max(0, self.per_hour - self._used)

    def spend(self, n: int) -> None:
        if n <= 0:
            return
        minute = self._minute()
        if self._buckets and self._buckets[-1][0] == minute:
            self._buckets[-1] = (minute, self._buckets[-1][1] + n)
        else:
            self._buckets.append((minute, n))
        self._used += n
