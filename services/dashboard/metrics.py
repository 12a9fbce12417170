"""Prometheus metrics (prometheus_client, a registry of its own per app): counters fed from the bus,
gauges refreshed from the read model and the disk report at each scrape."""

from __future__ import annotations

from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

from fgc_common.registry import EventType

ENCODE_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


class Metrics:
    def __init__(self) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        self.captures = Counter(
            "fgc_captures", "images stored, by camera (seen since the dashboard started)", ["camera"], registry=r
        )
        self.triggers = Counter("fgc_triggers", "capture triggers seen", registry=r)
        self.encode = Histogram(
            "fgc_encode_seconds",
            "JPEG XL encode time of each stored image",
            ["camera"],
            buckets=ENCODE_BUCKETS_S,
            registry=r,
        )
        self.errors = Counter("fgc_errors", "fgc.error events, by code and service", ["code", "service"], registry=r)
        self.gaps = Counter("fgc_sequence_gaps", "sequence gaps the recorder reported", registry=r)
        self.service_up = Gauge(
            "fgc_service_up", "1 if the service's retained status says online", ["service"], registry=r
        )
        self.camera_online = Gauge("fgc_camera_online", "1 if the camera is online", ["camera"], registry=r)
        self.spool_bytes = Gauge("fgc_spool_bytes", "bytes of frames waiting in the spool", registry=r)
        self.spool_files = Gauge("fgc_spool_files", "frames waiting in the spool", registry=r)
        self.disk_free = Gauge("fgc_output_disk_free_bytes", "free bytes on the output disk", registry=r)
        self.disk_total = Gauge("fgc_output_disk_total_bytes", "size of the output disk", registry=r)
        self.bus_up = Gauge(
            "fgc_dashboard_bus_connected", "1 while the dashboard's viewer connection is up", registry=r
        )

    def observe(self, event_type: str, data: dict[str, Any]) -> None:
        if event_type == EventType.IMAGE_STORED:
            cam = str(data.get("label", "?"))
            self.captures.labels(cam).inc()
            ms = data.get("encode_ms")
            if isinstance(ms, (int, float)) and ms >= 0:
                self.encode.labels(cam).observe(ms / 1000.0)
        elif event_type == EventType.CAMERA_TRIGGER:
            self.triggers.inc()
        elif event_type == EventType.ERROR:
            self.errors.labels(str(data.get("code", "?")), str(data.get("service", "?"))).inc()
        elif event_type == EventType.RECORDER_GAP:
            self.gaps.inc()

    def render(self, snapshot: dict[str, Any], bus_connected: bool) -> bytes:
        for s in snapshot["services"]:
            self.service_up.labels(s["name"]).set(1 if s["online"] else 0)
        for c in snapshot["cameras"]:
            self.camera_online.labels(c["label"]).set(1 if c["online"] else 0)
        d = snapshot.get("disk") or {}
        for gauge, key in (
            (self.spool_bytes, "spool_bytes"),
            (self.spool_files, "spool_files"),
            (self.disk_free, "free_bytes"),
            (self.disk_total, "total_bytes"),
        ):
            if isinstance(d.get(key), int):
                gauge.set(d[key])
        self.bus_up.set(1 if bus_connected else 0)
        return generate_latest(self.registry)
