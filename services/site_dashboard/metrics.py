"""Prometheus /metrics of the site dashboard: per-rig gauges, set from the fleet table at each scrape."""

from __future__ import annotations

from typing import Any

from prometheus_client import CollectorRegistry, Gauge, generate_latest

GAUGES = (
    ("online", "fgc_site_rig_online", "1 while something of the rig arrived within offline_after_s"),
    ("heard_s", "fgc_site_rig_heard_seconds", "seconds since the rig's last live message at the central broker"),
    ("captures_per_hour", "fgc_site_rig_captures_per_hour", "captures of the last hour in the site's catalog"),
    ("lag_events", "fgc_site_rig_uplink_lag_events", "events the site does not hold yet (the rig's uplink says)"),
    ("lag_images", "fgc_site_rig_uplink_lag_images", "images with an object the site has not confirmed"),
    ("oldest_unsent_s", "fgc_site_rig_uplink_oldest_unsent_seconds", "age of the rig's oldest item not at the site"),
    ("disk_free_bytes", "fgc_site_rig_disk_free_bytes", "free bytes on the rig's output disk"),
    ("open_errors", "fgc_site_rig_errors_last_hour", "fgc.error events of the last hour at the site"),
    ("events_at_site", "fgc_site_rig_events", "events of the rig the site holds"),
)


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.gauges = {key: Gauge(name, doc, ["rig"], registry=self.registry) for key, name, doc in GAUGES}
        self.bus_up = Gauge(
            "fgc_site_dashboard_bus_connected", "1 while the viewer connection is up", registry=self.registry
        )
        self.store_up = Gauge(
            "fgc_site_dashboard_store_up", "1 when PostgreSQL answered the last query", registry=self.registry
        )

    def render(self, rows: list[dict[str, Any]], bus: bool, store: bool) -> bytes:
        for row in rows:
            for key, gauge in self.gauges.items():
                v = row.get(key)
                if isinstance(v, bool):
                    v = 1 if v else 0
                if isinstance(v, (int, float)):
                    gauge.labels(row["rig"]).set(v)
        self.bus_up.set(1 if bus else 0)
        self.store_up.set(1 if store else 0)
        return generate_latest(self.registry)
