"""The one registry of event types and error codes: type -> schema -> topic -> QoS/retain -> publisher.

Subscriptions, validators, the AsyncAPI document, the C++ header the camera-service compiles against
(`services/camera_service/src/generated/registry.hpp`), the error schema's code list and the tests
derive from these tables, so a topic name or an error code is written exactly once (here). Topic
templates use {rig} and, where a channel has one, {label} or {service}. Regenerate what derives from
this file with `make generate`; a test fails when a generated file is stale.
"""

from __future__ import annotations

import string
from dataclasses import dataclass
from enum import StrEnum

TOPIC_ROOT = "fgc/{rig}"  # every topic of one rig starts here


def rig_root(rig: str) -> str:
    """fgc/<rig>: the prefix of every topic (and of every envelope source) of one rig."""
    return TOPIC_ROOT.format(rig=rig)


def rig_filter(rig: str) -> str:
    """fgc/<rig>/#: every topic of one rig (the recorder's and the tracers' subscription)."""
    return rig_root(rig) + "/#"


# ---- wire limits and identifier rules ----------------------------------------------------------------
# What every consumer in both languages holds to; the C++ header, the schemas' shared `$defs` and the
# error schema's bounds are generated from these (`make generate`), so a limit is written once, here.
MAX_PAYLOAD_BYTES = 64 * 1024  # an event on the wire; larger is input.too_large
MAX_JSON_DEPTH = 32  # nesting of arrays/objects; the deepest legitimate event is under 8
ERROR_MESSAGE_CHARS = 2048  # fgc.error `message`, truncated by the publisher (both languages)
ERROR_FIELD_CHARS = 1024  # fgc.error `topic` and `input` (the offending input), truncated
MAX_CAMERAS = 64  # camera labels one scheduler tracks
MAX_GRID_POINTS = 1024  # scan-grid waypoints: the scheduler publishes them all in its retained state
SPOOL_MAGIC = b"FGCSPL02"  # first bytes of a spool file as written (docs/spool-format.md)
SPOOL_MAGIC_V1 = b"FGCSPL01"  # the older version, still read: pixels as delivered, no orientation field
SPOOL_PREFIX_BYTES = len(SPOOL_MAGIC) + 4  # magic + the little-endian u32 length of the JSON header
# GenICam pixel formats a camera may be set to (the fake camera has them all): bytes per pixel
PIXEL_FORMATS: dict[str, int] = {
    "Mono8": 1,
    "Mono16": 2,
    "BayerGR8": 1,
    "BayerRG8": 1,
    "BayerGB8": 1,
    "BayerBG8": 1,
    "RGB8": 3,
}


@dataclass(frozen=True)
class Identifier:
    """A name that becomes a topic segment or a file-name component: ASCII letters, digits, _ and -."""

    name: str
    max_len: int
    summary: str
    reserved: tuple[str, ...] = ()  # words refused besides the pattern (checked by code, named in docs)

    @property
    def pattern(self) -> str:
        """The JSON Schema / pydantic pattern (anchored; `$` is end of input as in ECMAScript)."""
        return f"^[A-Za-z0-9_-]{{1,{self.max_len}}}$"


LABEL = Identifier("label", 32, "a camera label: a topic segment and a folder name", reserved=("cmd",))
CAPTURE_ID = Identifier("capture_id", 64, "a capture id (UUIDv7 or similar): a spool file-name component")
RIG_NAME = Identifier("rig_name", 32, "a rig's (or a site's) name: the second topic segment")
INSTANCE = Identifier("instance", 48, "a replica's name (encoder_worker instance): part of its broker user")
BROKER_USER = Identifier("broker_user", 64, "a broker user name (a service, a replica, a person)")
IDENTIFIERS: tuple[Identifier, ...] = (LABEL, CAPTURE_ID, RIG_NAME, INSTANCE, BROKER_USER)
LABEL_PATTERN, CAPTURE_ID_PATTERN, RIG_NAME_PATTERN, INSTANCE_PATTERN, BROKER_USER_PATTERN = (
    i.pattern for i in IDENTIFIERS
)


def shared_defs() -> dict[str, dict[str, object]]:
    """The schemas' shared `$defs` (schemas/defs.json; each event schema bundles the ones it `$ref`s)."""
    out: dict[str, dict[str, object]] = {
        i.name: {"type": "string", "pattern": i.pattern, "description": i.summary} for i in IDENTIFIERS
    }
    out["pixel_format"] = {"enum": list(PIXEL_FORMATS), "description": "GenICam pixel format"}
    out["motor_reject_cause"] = {
        "enum": [str(c) for c in MotorRejectCause],
        "description": "why the motor-gateway rejected a command (fgc_common.registry.MotorRejectCause)",
    }
    return out


class MotorRejectCause(StrEnum):
    """`cause` of a rejected fgc.motor.event: a consumer decides on it, never on the reason's words."""

    LINK_DOWN = "link_down"  # the serial link is down (a link_down event follows or came before)
    FIRMWARE = "firmware"  # the firmware answered ERR
    NO_REPLY = "no_reply"  # the firmware did not answer in time, or skipped it
    BUSY = "busy"  # too many commands await a reply
    INVALID = "invalid"  # out of the calibrated limits, or refused by the bus checks or the expiry
    RETAINED = "retained"  # a retained copy: commands are never retained
    WRITE_FAILED = "write_failed"  # the write to the port failed


class EventType(StrEnum):
    """Every event type, as a constant: a typo is an AttributeError at import, not a bad first publish."""

    SERVICE_STATUS = "fgc.service.status.v1"
    MOTOR_TELEMETRY = "fgc.motor.telemetry.v1"
    MOTOR_CMD = "fgc.motor.cmd.v1"
    MOTOR_EVENT = "fgc.motor.event.v1"
    CONTROL_SET = "fgc.control.set.v1"
    CONTROL_RESULT = "fgc.control.result.v1"
    SCHEDULER_STATE = "fgc.scheduler.state.v1"
    CAMERA_TRIGGER = "fgc.camera.trigger.v1"
    CAMERA_FRAME = "fgc.camera.frame.v1"
    CAMERA_STATUS = "fgc.camera.status.v1"
    IMAGE_STORED = "fgc.image.stored.v1"
    ERROR = "fgc.error.v1"
    RECORDER_GAP = "fgc.recorder.gap.v1"
    RETENTION_DELETED = "fgc.retention.deleted.v1"
    UPLINK_STATE = "fgc.uplink.state.v1"
    UPLINK_UPLOADED = "fgc.uplink.uploaded.v1"
    UPLINK_UNSENT = "fgc.uplink.unsent.v1"


@dataclass(frozen=True)
class EventKind:
    type: str
    topic: str  # template, e.g. "fgc/{rig}/camera/{label}/frame"
    qos: int
    retain: bool
    publishers: tuple[str, ...]  # roles that may publish it ("*": every service, its own topic only)
    summary: str
    # services that consume it (the ones that validate it and act on it); the recorder and the
    # read-all roles (operator, viewer, dashboard) read every channel and are not listed
    subscribers: tuple[str, ...] = ()
    # commands only: the MQTT v5 message expiry the publisher sets, and the default for how far (either
    # way) the envelope time may be from the consumer's clock before it refuses one (docs/events.md,
    # "Commands expire"), so a move queued while its consumer was away is not run later
    expiry_s: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "type", str(self.type))  # a plain str, whatever the caller passed

    @property
    def schema_file(self) -> str:
        return f"events/{self.type}.json"

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(f for _, f, _, _ in string.Formatter().parse(self.topic) if f and f != "rig")

    def topic_for(self, rig: str, **params: str) -> str:
        return self.topic.format(rig=rig, **params)

    def filter_for(self, rig: str, **params: str) -> str:
        """An MQTT subscription filter: every parameter not given becomes '+'."""
        values = {p: params.get(p, "+") for p in self.params}
        return self.topic.format(rig=rig, **values)


_R = TOPIC_ROOT
T = EventType

# fmt: off
EVENTS: tuple[EventKind, ...] = (
    EventKind(T.SERVICE_STATUS, _R + "/{service}/status", 1, True, ("*",),
              "Availability, version and config digest of one service; the offline last will is retained by the broker.", ("scheduler",)),
    EventKind(T.MOTOR_TELEMETRY, _R + "/motor/telemetry", 0, False, ("motor_gateway",),
              "Per axis: state, encoder counts, degrees and flags, one per firmware ST line.", ("scheduler",)),
    EventKind(T.MOTOR_CMD, _R + "/motor/cmd", 1, False, ("scheduler",),
              "Move (yaw, pitch in degrees), stop or home, with a command id.", ("motor_gateway",), expiry_s=5),
    EventKind(T.MOTOR_EVENT, _R + "/motor/event", 1, False, ("motor_gateway",),
              "Command accepted / rejected, fault, link up / down, malformed line counts.", ("scheduler",)),
    EventKind(T.CONTROL_SET, _R + "/control/set", 1, False, ("operator",),
              "Operator request: control code, target heading, pause/resume, interval; the uplink's pause/resume.", ("scheduler", "uplink"), expiry_s=60),
    EventKind(T.CONTROL_RESULT, _R + "/control/result", 1, False, ("scheduler", "uplink"),
              "Accepted or rejected with the reason, echoing the request's correlation id.", ("operator",)),
    EventKind(T.SCHEDULER_STATE, _R + "/scheduler/state", 1, True, ("scheduler",),
              "Mode, phase, grid index, target, last capture; the scheduler resumes from it.", ("scheduler",)),
    EventKind(T.CAMERA_TRIGGER, _R + "/camera/cmd/trigger", 1, False, ("scheduler",),
              "Trigger the cameras for one capture, carrying the encoder yaw/pitch and unix_ms.", ("camera_service",), expiry_s=5),
    EventKind(T.CAMERA_FRAME, _R + "/camera/{label}/frame", 1, False, ("camera_service",),
              "One whole frame written to the spool.", ("encoder_worker", "scheduler")),
    EventKind(T.CAMERA_STATUS, _R + "/camera/{label}/status", 1, True, ("camera_service",),
              "Per camera online/offline, model, serial, applied settings, counters.", ("scheduler",)),
    EventKind(T.IMAGE_STORED, _R + "/image/{label}/stored", 1, False, ("encoder_worker",),
              "The CamEvent: a frame stored as JPEG XL, with position, size and encode time.", ()),
    EventKind(T.ERROR, _R + "/error", 1, False, ("*",),
              "A service reporting input it rejected or a failure it survived.", ()),
    EventKind(T.RECORDER_GAP, _R + "/recorder/gap", 1, False, ("recorder",),
              "A source skipped sequence numbers.", ()),
    EventKind(T.RETENTION_DELETED, _R + "/retention/deleted", 1, False, ("recorder",),
              "Retention deleted one stored image (its .jxl, thumbnail and sidecar): why, and what it was.", ()),
    EventKind(T.UPLINK_STATE, _R + "/uplink/state", 1, True, ("uplink",),
              "The uplink's links, lag (events, images, bytes, oldest unsent) and the site's cursors.", ()),
    EventKind(T.UPLINK_UPLOADED, _R + "/uplink/uploaded", 1, False, ("uplink",),
              "The site's S3 store confirmed one object (image, thumbnail or sidecar) with its sha256.", ()),
    EventKind(T.UPLINK_UNSENT, _R + "/uplink/unsent", 1, False, ("uplink",),
              "Retention deleted an image before the site had it: what never left the rig.", ()),
)
# fmt: on


class ErrorCode(StrEnum):
    """Every fgc.error.v1 code, with what it means and who reports it.

    The error schema enumerates exactly these codes (generated), so a code not listed here fails the
    publisher's own validation; the C++ camera-service compiles against the same list.
    """

    summary: str
    raised_by: tuple[str, ...]

    def __new__(cls, code: str, summary: str, raised_by: tuple[str, ...]) -> ErrorCode:
        member = str.__new__(cls, code)
        member._value_ = code
        member.summary = summary
        member.raised_by = raised_by
        return member

    # fmt: off
    # input: what every consumer reports about a message it would not act on
    INPUT_TOO_LARGE = "input.too_large", f"payload over the size limit ({MAX_PAYLOAD_BYTES // 1024} KiB)", ("*",)
    INPUT_MALFORMED_JSON = ("input.malformed_json",
                            "not JSON, or NaN / Infinity (Python's json accepts them by default)", ("*",))
    INPUT_INVALID_ENVELOPE = "input.invalid_envelope", "envelope schema, or `dataschema` not matching `type`", ("*",)
    INPUT_UNKNOWN_TYPE = "input.unknown_type", "a `type` with no schema", ("*",)
    INPUT_UNEXPECTED_TYPE = "input.unexpected_type", "a type the subscription does not take", ("*",)
    INPUT_INVALID_DATA = "input.invalid_data", "data schema", ("*",)
    INPUT_TOPIC_MISMATCH = ("input.topic_mismatch",
                            "a valid event on a topic its type does not belong on, or whose data contradicts the topic", ("*",))
    INPUT_NOT_UTF8 = "input.not_utf8", "payload not UTF-8, or a \\u escape of a lone surrogate", ("*",)
    INPUT_TOO_DEEP = ("input.too_deep",
                      f"arrays/objects nested deeper than {MAX_JSON_DEPTH} levels (refused before a deep value is built)", ("*",))
    INPUT_DUPLICATE_KEY = "input.duplicate_key", "a JSON object with the same key twice", ("*",)
    INPUT_NUMBER_OUT_OF_RANGE = ("input.number_out_of_range",
                                 "an integer outside int64 (what SQLite and C++ hold), a number that overflows a double, "
                                 "or a value beyond what the consumer holds (a unix_ms past 9999)", ("*",))
    INPUT_INVALID_TIME = ("input.invalid_time",
                          "a timestamp that matches the pattern but is no real instant (month 13, year 0000)", ("*",))
    INPUT_RETAINED = ("input.retained",
                      "a retained copy of a type that is never retained (a stale command or request); never acted on", ("*",))
    INPUT_EXPIRED = ("input.expired",
                     "a command whose envelope time is further from now than its expiry, either way; not acted on",
                     ("motor_gateway", "camera_service", "scheduler", "uplink"))
    HANDLER_EXCEPTION = "handler.exception", "the handler raised (a bug); the message was dropped, the service goes on", ("*",)
    # recorder
    STORAGE_WRITE_FAILED = ("storage.write_failed",
                            "the event database could not commit (disk full, locked, I/O error); retried, nothing acked", ("recorder",))
    RECORDER_UNSTORABLE = ("recorder.unstorable",
                           "a message the database refused on its own (not the storage); kept in `rejected`, acked", ("recorder",))
    RECORDER_QUEUE_FULL = ("recorder.queue_full",
                           "the writer queue reached its byte or count bound; the network thread waits (back-pressure)", ("recorder",))
    RECORDER_SOURCES_EVICTED = ("recorder.sources_evicted",
                                "more sources than the gap tracker keeps; the least recently seen were forgotten", ("recorder",))
    RETENTION_DELETE_FAILED = "retention.delete_failed", "retention could not delete a file (kept, retried)", ("recorder",)
    OUTPUT_DISK_FULL = ("output.disk_full",
                        "the output disk is below its free-space floor and nothing more may be deleted", ("recorder",))
    # scheduler
    SCHEDULER_INTERNAL = "scheduler.internal", "the scheduler core raised on an input (a bug); input skipped", ("scheduler",)
    SCHEDULER_BAD_RETAINED_STATE = ("scheduler.bad_retained_state",
                                    "the retained scheduler state could not be used; started from the config", ("scheduler",))
    SCHEDULER_MOTOR_FAULT = "scheduler.motor_fault", "telemetry reports a motor fault; no moves until it clears", ("scheduler",)
    SCHEDULER_MOVE_REJECTED = "scheduler.move_rejected", "the motor-gateway rejected a move command", ("scheduler",)
    SCHEDULER_MOVE_TIMEOUT = "scheduler.move_timeout", "a move did not settle in time; STOP sent, waypoint skipped", ("scheduler",)
    SCHEDULER_TRIGGER_TIMEOUT = ("scheduler.trigger_timeout",
                                 "a camera sent no frame for a capture in time; the capture advanced without it", ("scheduler",))
    SCHEDULER_CAMERA_LOST = "scheduler.camera_lost", "a camera went offline while a capture waited for it", ("scheduler",)
    SCHEDULER_HELD = ("scheduler.held",
                      "capture held: a camera's spool is full or the motor link is down; resumes by itself", ("scheduler",))
    SCHEDULER_TOO_MANY_CAMERAS = ("scheduler.too_many_cameras",
                                  f"a camera status for a label beyond the {MAX_CAMERAS} the scheduler tracks; ignored", ("scheduler",))
    # camera-service
    CAMERA_NONE_ONLINE = "camera.none_online", "a trigger arrived while no camera was online", ("camera_service",)
    CAMERA_UNKNOWN_LABEL = "camera.unknown_label", "a trigger named a camera label this service does not have", ("camera_service",)
    CAMERA_BUSY = "camera.busy", "a camera was still busy with the previous capture", ("camera_service",)
    CAMERA_OFFLINE = "camera.offline", "a camera was (or went) offline for this capture", ("camera_service",)
    CAMERA_TRIGGER_FAILED = "camera.trigger_failed", "the software trigger could not be sent to the camera", ("camera_service",)
    CAMERA_STREAM_FAILED = "camera.stream_failed", "the camera's stream failed while waiting for the frame", ("camera_service",)
    CAMERA_TIMEOUT = "camera.timeout", "no frame arrived within frame_timeout_ms", ("camera_service",)
    CAMERA_FRAME_INCOMPLETE = ("camera.frame_incomplete",
                               "the frame's buffer was not whole (missing or resent packets)", ("camera_service",))
    CAMERA_FRAME_MISMATCH = ("camera.frame_mismatch",
                             "the frame's size or pixel format differs from the configured one", ("camera_service",))
    CAMERA_DUPLICATE_CAPTURE = ("camera.duplicate_capture",
                                "a capture id already taken (remembered across restarts); refused, no image overwritten", ("camera_service",))
    # spool (camera-service writes, encoder-worker reads)
    SPOOL_DIR_FAILED = "spool.dir_failed", "the spool directory cannot be created or is not a directory", ("camera_service",)
    SPOOL_WRITE_FAILED = "spool.write_failed", "a spool file could not be written", ("camera_service",)
    SPOOL_FULL = ("spool.full",
                  "the spool is at its byte quota (spool_max_bytes): the frame was not written; capture is held until space returns",
                  ("camera_service",))
    SPOOL_EXISTS = "spool.exists", "a spool file of that capture and camera exists already (never overwritten)", ("camera_service",)
    SPOOL_READ_FAILED = "spool.read_failed", "a spool file could not be read", ("camera_service", "encoder_worker")
    SPOOL_BAD_MAGIC = "spool.bad_magic", f"a spool file does not start with {SPOOL_MAGIC.decode()} (or the older {SPOOL_MAGIC_V1.decode()})", ("camera_service", "encoder_worker")
    SPOOL_TRUNCATED = "spool.truncated", "a spool file is shorter than its header says", ("camera_service", "encoder_worker")
    SPOOL_BAD_HEADER = "spool.bad_header", "a spool file's header is not valid", ("camera_service", "encoder_worker")
    SPOOL_BAD_PAYLOAD = "spool.bad_payload", "a spool file holds more pixel bytes than its header says", ("encoder_worker",)
    SPOOL_REJECTED_DROPPED = ("spool.rejected_dropped",
                              "rejected/ in the spool was over its bound; the oldest file was deleted", ("encoder_worker",))
    # encoder-worker
    ENCODER_BAD_SPOOL_PATH = ("encoder.bad_spool_path",
                              "a frame event names a file outside the spool, or not the file of its capture", ("encoder_worker",))
    ENCODER_READ_FAILED = "encoder.read_failed", "a spool file could not be read (retried)", ("encoder_worker",)
    ENCODER_ENCODE_FAILED = "encoder.encode_failed", "libjxl could not encode a frame (moved aside) or ran out of memory", ("encoder_worker",)
    ENCODER_WRITE_FAILED = "encoder.write_failed", "the .jxl or its thumbnail could not be written (frame kept, retried)", ("encoder_worker",)
    ENCODER_NAME_TAKEN = ("encoder.name_taken",
                          "another capture holds <label>/<unix_ms>.jxl (clock stepped back, replayed trigger): stored as <unix_ms>-<n>.jxl",
                          ("encoder_worker",))
    # uplink
    UPLINK_LINK_DOWN = ("uplink.link_down",
                        "the site's PostgreSQL or S3 store is unreachable; retried with backoff, nothing lost", ("uplink",))
    UPLINK_REFUSED = ("uplink.refused",
                      "the site refused a batch or an object for a reason that is not the link (rights, schema)", ("uplink",))
    UPLINK_OBJECT_CONFLICT = ("uplink.object_conflict",
                              "the site holds another object under this key (other sha256): never overwritten", ("uplink",))
    UPLINK_BAD_DIGEST = ("uplink.bad_digest",
                         "a file's bytes do not match the sha256 of its CamEvent: the store refused it", ("uplink",))
    UPLINK_FILE_MISSING = ("uplink.file_missing",
                           "a catalogued image, thumbnail or sidecar is not on disk; not uploaded", ("uplink",))
    # fmt: on


ERRORS: tuple[ErrorCode, ...] = tuple(ErrorCode)

BY_TYPE: dict[str, EventKind] = {k.type: k for k in EVENTS}


def kind(event_type: str) -> EventKind:
    try:
        return BY_TYPE[event_type]
    except KeyError:
        raise KeyError(f"unknown event type {event_type!r}; add it to fgc_common.registry") from None


# ---- the service roster ----------------------------------------------------------------------------
# Every program of a rig, once. Its name is its folder, config table, broker user, log name, status topic
# segment, supervisord program and systemd unit (`fgc-<name>.service`) and OS user (`fgc-<name>`); the
# ACL's service roles (fgc_common.access), `make run`'s supervisord.conf, the systemd units
# (fgc_contracts.deploy_units, from fgc_common.confinement), the C++ list of config tables and the tests' lists all derive from it.
COMMON_TABLES = ("rig", "broker", "logging")  # read by every service besides its own table


@dataclass(frozen=True)
class Service:
    name: str
    summary: str  # one line: the unit's Description, the supervisord comment
    command: str  # relative to the checkout (make run) or the install prefix (systemd)
    language: str  # "python", "c++" or "program" (not ours: Mosquitto, Aravis' fake cameras)
    simulator: bool = False  # simulation only: started for a config with a [motor_sim] table / fgc-sim.target
    bus_user: bool = True  # a broker user of its own (the broker and the simulators have none)
    reads_all: bool = False  # reads every channel (the registry lists only the services that act on one)
    scaled: bool = False  # one broker user per replica, `<name>_<instance>` (fgc_common.credentials.claim_slot)
    extra_users: tuple[tuple[str, str], ...] = ()  # more broker users of this process: (user, role)
    notify: bool = True  # sd_notify READY/WATCHDOG/STOPPING from its own loop
    optional: bool = False  # runs only for a config with its own table (make run's FGC_<NAME>; not in fgc.target)

    @property
    def config_tables(self) -> tuple[str, ...]:
        """The config tables it validates: the common ones and its own (the broker's is [mosquitto])."""
        return (*COMMON_TABLES, "mosquitto" if self.name == "broker" else self.name)


# fmt: off
SERVICES: tuple[Service, ...] = (
    Service("broker", "Eclipse Mosquitto on the rig config's [broker] host and port", "deploy/scripts/broker.sh",
            "program", bus_user=False),
    Service("motor_sim", "SIMULATION ONLY: the motor firmware emulator on a pty", ".venv/bin/python -m motor_sim",
            "python", simulator=True, bus_user=False),
    Service("cameras", "SIMULATION ONLY: four Aravis fake GigE Vision cameras on 127.0.0.1-4",
            "services/camera_service/fake-cameras.sh 4", "program", simulator=True, bus_user=False, notify=False),
    Service("motor_gateway", "the serial link to the motor firmware", ".venv/bin/python -m motor_gateway", "python"),
    Service("scheduler", "the capture state machine", ".venv/bin/python -m scheduler", "python"),
    Service("camera_service", "up to four GigE Vision cameras (C++, Aravis)", "build/camera_service/fgc-camera-service",
            "c++"),
    Service("encoder_worker", "JPEG XL encoding of every frame", ".venv/bin/python -m encoder_worker", "python",
            scaled=True),
    Service("recorder", "the append-only event store", ".venv/bin/python -m recorder", "python", reads_all=True),
    Service("dashboard", "live status, captures and controls in the browser", ".venv/bin/python -m dashboard",
            "python", reads_all=True, extra_users=(("dashboard_control", "operator"),)),
    Service("uplink", "the event store and the images shipped to the site (a config with [uplink])",
            ".venv/bin/python -m uplink", "python", optional=True),
)
# fmt: on

SERVICE_BY_NAME: dict[str, Service] = {s.name: s for s in SERVICES}
BUS_SERVICES: tuple[str, ...] = tuple(s.name for s in SERVICES if s.bus_user)  # each its own broker role
SIMULATORS: tuple[str, ...] = tuple(s.name for s in SERVICES if s.simulator)


def service(name: str) -> Service:
    try:
        return SERVICE_BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown service {name!r}; add it to fgc_common.registry.SERVICES") from None
