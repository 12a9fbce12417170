"""The writer's inbox: a FIFO bounded by message count and by payload bytes, so a flood of large
messages cannot exhaust memory while the writer is slow (a full disk, a locked database).

put() blocks while the bound is reached (the network thread then stops reading the socket: the
broker keeps the rest, un-acked, for the persistent session) and reports each time that starts.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any


class Full(Exception):
    """put() timed out while the inbox stayed at its bound."""


class Empty(Exception):
    """get() timed out with nothing to take."""


class Inbox:
    def __init__(self, max_items: int, max_bytes: int, on_full: Callable[[int, int], None] | None = None):
        self.max_items = max_items
        self.max_bytes = max_bytes
        self.on_full = on_full  # (items, bytes) when a put() first has to wait
        self._items: deque[tuple[Any, int]] = deque()
        self._bytes = 0
        self._cond = threading.Condition()
        self.full_episodes = 0
        self._full = False  # reported once an episode; cleared when it has drained to half

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    @property
    def bytes(self) -> int:
        with self._cond:
            return self._bytes

    def _room(self, size: int) -> bool:
        if not self._items:
            return True  # one message larger than the whole bound still goes through, alone
        return len(self._items) < self.max_items and self._bytes + size <= self.max_bytes

    def put(self, item: Any, size: int = 0, timeout: float | None = None) -> None:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            if not self._room(size) and not self._full:
                self._full = True
                self.full_episodes += 1
                if self.on_full is not None:
                    self.on_full(len(self._items), self._bytes)
            while not self._room(size):
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise Full
                self._cond.wait(left)
            self._items.append((item, size))
            self._bytes += size
            self._cond.notify_all()

    def get(self, timeout: float | None = None) -> Any:
        return self.get_many(1, timeout)[0]

    def get_many(self, max_items: int, timeout: float | None = None) -> list[Any]:
        """Up to max_items (at least one) in FIFO order, waiting up to timeout for the first: one lock
        and one wake-up of a waiting put() for everything taken, not one a message."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._items:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise Empty
                self._cond.wait(left)
            out = []
            for _ in range(min(max(1, max_items), len(self._items))):
                item, size = self._items.popleft()
                self._bytes -= size
                out.append(item)
            if self._full and len(self._items) <= self.max_items // 2 and self._bytes <= self.max_bytes // 2:
                self._full = False
            self._cond.notify_all()
            return out

    def get_nowait(self) -> Any:
        return self.get(timeout=0)

    def empty(self) -> bool:
        with self._cond:
            return not self._items
