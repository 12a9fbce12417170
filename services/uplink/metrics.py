"""Prometheus /metrics of the uplink (a registry of its own), refreshed from each state event's data."""

from __future__ import annotations

from typing import Any

from prometheus_client import CollectorRegistry, Gauge

from .transitions import LinkState


class Metrics:
    def __init__(self) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        g = Gauge
        self.lag_events = g("fgc_uplink_lag_events", "events the site does not hold yet, by lane", ["lane"], registry=r)
        self.lag_images = g("fgc_uplink_lag_images", "catalogued images the site has not confirmed", registry=r)
        self.lag_bytes = g("fgc_uplink_lag_bytes", "bytes of those images", registry=r)
        self.oldest = g("fgc_uplink_oldest_unsent_seconds", "age of the oldest item not at the site", registry=r)
        self.link = g("fgc_uplink_link_state", "1 for the link's current state", ["link", "state"], registry=r)
        self.shipped = g("fgc_uplink_shipped", "since start: events, duplicates, objects, bytes", ["what"], registry=r)
        self.cursor = g("fgc_uplink_cursor", "the last store position the site holds, by lane", ["lane"], registry=r)
        self.paused = g("fgc_uplink_paused", "1 while an operator paused the uplink", registry=r)

    def update(self, data: dict[str, Any]) -> None:
        lag = data["lag"]
        self.lag_events.labels("events").set(lag["events"])
        self.lag_events.labels("telemetry").set(lag["telemetry"])
        self.lag_images.set(lag["images"])
        self.lag_bytes.set(lag["bytes"])
        self.oldest.set(lag["oldest_unsent_s"] or 0.0)
        for name, state in data["links"].items():
            for s in LinkState:
                self.link.labels(name, s.value).set(1.0 if s.value == state else 0.0)
        for what, n in data["shipped"].items():
            self.shipped.labels(what).set(n)
        for lane, pos in data["cursors"].items():
            self.cursor.labels(lane).set(pos)
        self.paused.set(1.0 if data["paused"] else 0.0)
