"""One link's state as the shell keeps it: the transition table's state, its backoff, the last failure."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from .pacing import Backoff
from .transitions import LinkState, LinkTrigger, next_state

log = logging.getLogger("fgc.uplink.links")


@dataclass
class Link:
    name: str
    backoff: Backoff
    state: LinkState = LinkState.CONNECTING
    retry_at: float = 0.0
    reason: str = ""
    failures: int = 0
    reported: bool = False  # the current outage's uplink.link_down was published
    transitions: list[tuple[LinkState, LinkTrigger, LinkState]] = field(default_factory=list)

    def fire(self, trigger: LinkTrigger) -> bool:
        """Move along the table's edge; True when the state changed."""
        new = next_state(self.state, trigger)
        changed = new != self.state
        self.transitions.append((self.state, trigger, new))
        if changed:
            log.info("%s link: %s -> %s (%s)", self.name, self.state.value, new.value, trigger.value)
        self.state = new
        return changed

    def up(self) -> bool:
        changed = self.fire(LinkTrigger.CONNECTED)
        self.backoff.succeeded()
        self.reason, self.reported = "", False
        return changed

    def failed(self, reason: str, now: float) -> bool:
        changed = self.fire(LinkTrigger.FAILED)
        self.failures += 1
        self.reason = reason
        self.retry_at = now + self.backoff.failed()
        return changed

    def due(self, now: float) -> bool:
        """DOWN with its backoff run out: fire RETRY. True while there is something to try."""
        if self.state == LinkState.DOWN and now >= self.retry_at:
            self.fire(LinkTrigger.RETRY)
        return self.state in (LinkState.CONNECTING, LinkState.UP)
