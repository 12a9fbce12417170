"""The one registry of event types: type -> schema -> topic -> QoS/retain -> publisher.

Subscriptions, validators, the AsyncAPI document and the tests derive from this table, so a topic
name is written exactly once (here). Topic templates use {rig} and, where a channel has one, {label}
or {service}.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EventKind:
    type: str
    topic: str  # template, e.g. "fgc/{rig}/camera/{label}/frame"
    qos: int
    retain: bool
    publishers: tuple[str, ...]
    summary: str

    @property
    def schema_file(self) -> str:
        return f"events/{self.type}.json"

    @property
    def params(self) -> tuple[str, ...]:
        import string

        return tuple(f for _, f, _, _ in string.Formatter().parse(self.topic) if f and f != "rig")

    def topic_for(self, rig: str, **params: str) -> str:
        return self.topic.format(rig=rig, **params)

    def filter_for(self, rig: str, **params: str) -> str:
        """An MQTT subscription filter: every parameter not given becomes '+'."""
        values = {p: params.get(p, "+") for p in self.params}
        return self.topic.format(rig=rig, **values)


EVENTS: tuple[EventKind, ...] = (
    EventKind("fgc.service.status.v1", "fgc/{rig}/{service}/status", 1, True, ("*",),
              "Availability, version and config digest of one service; the offline last will is retained by the broker."),
    EventKind("fgc.motor.telemetry.v1", "fgc/{rig}/motor/telemetry", 0, False, ("motor_gateway",),
              "Per axis: state, encoder counts, degrees and flags, one per firmware ST line."),
    EventKind("fgc.motor.cmd.v1", "fgc/{rig}/motor/cmd", 1, False, ("scheduler",),
              "Move (yaw, pitch in degrees), stop or home, with a command id."),
    EventKind("fgc.motor.event.v1", "fgc/{rig}/motor/event", 1, False, ("motor_gateway",),
              "Command accepted / rejected, fault, link up / down, malformed line counts."),
    EventKind("fgc.control.set.v1", "fgc/{rig}/control/set", 1, False, ("operator",),
              "Operator request: control code, target heading, pause/resume, interval."),
    EventKind("fgc.control.result.v1", "fgc/{rig}/control/result", 1, False, ("scheduler",),
              "Accepted or rejected with the reason, echoing the request's correlation id."),
    EventKind("fgc.scheduler.state.v1", "fgc/{rig}/scheduler/state", 1, True, ("scheduler",),
              "Mode, phase, grid index, target, last capture; the scheduler resumes from it."),
    EventKind("fgc.camera.trigger.v1", "fgc/{rig}/camera/cmd/trigger", 1, False, ("scheduler",),
              "Trigger the cameras for one capture, carrying the encoder yaw/pitch and unix_ms."),
    EventKind("fgc.camera.frame.v1", "fgc/{rig}/camera/{label}/frame", 1, False, ("camera_service",),
              "One whole frame written to the spool."),
    EventKind("fgc.camera.status.v1", "fgc/{rig}/camera/{label}/status", 1, True, ("camera_service",),
              "Per camera online/offline, model, serial, applied settings, counters."),
    EventKind("fgc.image.stored.v1", "fgc/{rig}/image/{label}/stored", 1, False, ("encoder_worker",),
              "The CamEvent: a frame stored as JPEG XL, with position, size and encode time."),
    EventKind("fgc.error.v1", "fgc/{rig}/error", 1, False, ("*",),
              "A service reporting input it rejected or a failure it survived."),
    EventKind("fgc.recorder.gap.v1", "fgc/{rig}/recorder/gap", 1, False, ("recorder",),
              "A source skipped sequence numbers."),
)

BY_TYPE: dict[str, EventKind] = {k.type: k for k in EVENTS}


def kind(event_type: str) -> EventKind:
    try:
        return BY_TYPE[event_type]
    except KeyError:
        raise KeyError(f"unknown event type {event_type!r}; add it to fgc_common.registry") from None
