"""The contract matrix, derived from the registry and the schema examples (nothing here names a topic).

Consume rows: for every (service, event type) the registry lists as subscriber -> subscribed type (and
the recorder, the reader of every channel), every example of that type, every envelope example and a
few generic cases, each with what the service must do: accept it, or reject it with the documented
fgc.error code (docs/events.md):
  valid-*.json of the type            accepted (handed to the service; it may still refuse it on its own
                                      terms, e.g. a frame outside its spool: that is not a contract error)
  invalid-*.json of the type          input.invalid_data        (the data schema)
  envelope/invalid-type-unknown.json  input.unknown_type
  envelope/invalid-duplicate-key.json input.duplicate_key       (these three: the parser's own checks,
  envelope/invalid-sequence-beyond-*  input.number_out_of_range  before the schema; docs/events.md)
  envelope/invalid-time-month-13,
           invalid-time-year-0000     input.invalid_time
  envelope/invalid-*.json             input.invalid_envelope
  a valid event of another type       input.unexpected_type     (the recorder: input.topic_mismatch)
  not JSON                            input.malformed_json
  over 64 KiB                         input.too_large

Publish rows: for every service the registry lists as a publisher of a type (every service for the
'*' types), the type must be seen from it in its contract run, on the registry's topic with the
registry's QoS and retain flag.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fgc_common import registry
from fgc_common.registry import ErrorCode, EventType

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "schemas" / "examples"
RIG = "rig1"
LABEL = r"(?!cmd$)" + registry.LABEL_PATTERN[1:-1]  # a camera label, not the reserved word

# who consumes everything without being listed as a subscriber (registry.EventKind.subscribers)
READERS_OF_EVERYTHING = ("recorder",)
# the services (or roles) that run in this matrix, each as a real process or its shell on a real bus
SERVICES = ("scheduler", "motor_gateway", "camera_service", "encoder_worker", "recorder", "operator", "uplink")
ROLES_THAT_ARE_NOT_SERVICES = ("operator",)  # run as the `fgc control` CLI


# Where a service answers differently from the documented code today: (service, case) -> the code it
# gives and why. The matrix expects exactly that code, so fixing the service fails the row until the
# entry is deleted here. Keep this empty; each entry is a bug report.
# (service, case) -> (the code it answers instead, why): none today; a deviation found is fixed, or
# listed here with its reason until it is
KNOWN_DEVIATIONS: dict[tuple[str, str], tuple[str, str]] = {}


@dataclass(frozen=True)
class ConsumeRow:
    service: str
    event_type: str
    case: str  # e.g. "valid-move", "invalid-unknown-action", "envelope/invalid-id-missing", "not-json"
    payload: bytes
    expect: str | None  # None: accepted; else the fgc.error code (recorder: the rejected row's code)

    @property
    def id(self) -> str:
        return f"{self.service}:{self.event_type}:{self.case}"


def subscriptions() -> set[tuple[str, str]]:
    """(service, type) of every consumer the registry knows, plus the readers of everything."""
    pairs = {(s, k.type) for k in registry.EVENTS for s in k.subscribers}
    pairs |= {(s, k.type) for k in registry.EVENTS for s in READERS_OF_EVERYTHING}
    return pairs


def publications() -> set[tuple[str, str]]:
    """(service, type) of every publisher the registry knows; '*' is each service of the matrix."""
    services = [s for s in SERVICES if s not in ROLES_THAT_ARE_NOT_SERVICES]
    out = set()
    for k in registry.EVENTS:
        for p in k.publishers:
            out |= {(s, k.type) for s in services} if p == "*" else {(p, k.type)}
    return out


def _examples(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.json"))


ENVELOPE_CODES = {
    "invalid-type-unknown": ErrorCode.INPUT_UNKNOWN_TYPE,
    # the parser's own checks, before the schema (docs/events.md, "What a consumer does with a message")
    "invalid-duplicate-key": ErrorCode.INPUT_DUPLICATE_KEY,
    "invalid-sequence-beyond-64-bits": ErrorCode.INPUT_NUMBER_OUT_OF_RANGE,
    "invalid-sequence-beyond-int64": ErrorCode.INPUT_NUMBER_OUT_OF_RANGE,
    "invalid-time-month-13": ErrorCode.INPUT_INVALID_TIME,
    "invalid-time-year-0000": ErrorCode.INPUT_INVALID_TIME,
}


def envelope_code(name: str) -> str:
    return ENVELOPE_CODES.get(name, ErrorCode.INPUT_INVALID_ENVELOPE)


def foreign_example(event_type: str) -> bytes:
    """A valid event of some other type (for the unexpected-type row)."""
    other = EventType.MOTOR_CMD if event_type != EventType.MOTOR_CMD else EventType.CAMERA_TRIGGER
    return _first_valid(other)


def _first_valid(event_type: str) -> bytes:
    return next(p for p in _examples(EXAMPLES / event_type) if p.name.startswith("valid-")).read_bytes()


def consume_rows(service: str, event_type: str) -> list[ConsumeRow]:
    rows: list[ConsumeRow] = []
    for p in _examples(EXAMPLES / event_type):
        expect = None if p.name.startswith("valid-") else ErrorCode.INPUT_INVALID_DATA
        rows.append(ConsumeRow(service, event_type, p.stem, p.read_bytes(), expect))
    for p in _examples(EXAMPLES / "envelope"):
        if p.name.startswith("invalid-"):
            rows.append(ConsumeRow(service, event_type, f"envelope/{p.stem}", p.read_bytes(), envelope_code(p.stem)))
    foreign = ErrorCode.INPUT_TOPIC_MISMATCH if service in READERS_OF_EVERYTHING else ErrorCode.INPUT_UNEXPECTED_TYPE
    rows.append(ConsumeRow(service, event_type, "another-type", foreign_example(event_type), foreign))
    rows.append(ConsumeRow(service, event_type, "not-json", b'{"not": json', ErrorCode.INPUT_MALFORMED_JSON))
    rows.append(ConsumeRow(service, event_type, "too-large", b" " * (64 * 1024 + 1), ErrorCode.INPUT_TOO_LARGE))
    return [_with_deviation(r) for r in rows]


def _with_deviation(row: ConsumeRow) -> ConsumeRow:
    known = KNOWN_DEVIATIONS.get((row.service, row.case))
    if known is None:
        return row
    return ConsumeRow(row.service, row.event_type, row.case + " (known deviation)", row.payload, known[0])


def topic_for(event_type: str, payload: bytes, **params: str) -> str:
    """The registry's topic for a row; parameters not given come from the example (its service, its
    camera label) or are 'cam0'."""
    kind = registry.kind(event_type)
    try:
        doc: Any = json.loads(payload)
    except ValueError:
        doc = None
    doc = doc if isinstance(doc, dict) else {}
    data = doc.get("data") if isinstance(doc.get("data"), dict) else {}
    source = str(doc.get("source", ""))
    label = data.get("label")
    service = data.get("service")
    derived = {
        # the data's own field first: the consumers check that the topic agrees with it (input.topic_mismatch)
        "service": service
        if isinstance(service, str) and re.fullmatch(r"[a-z0-9_]{1,64}", service)
        else source.rsplit("/", 1)[-1]
        if source.count("/") == 2
        else "camera_service",
        "label": label if isinstance(label, str) and re.fullmatch(LABEL, label) else "cam0",
    }
    values = {p: params.get(p, derived[p]) for p in kind.params}
    return kind.topic_for(RIG, **values)


def sendable(event_type: str, payload: bytes, valid: bool, **params: str) -> bytes:
    """The row's payload as a live publisher would send it now on the topic the consumer takes:

    - a command's envelope `time` set to now (commands expire after the registry's expiry_s; the
      examples are dated once), unless the time is itself what the example is about (no real instant);
    - in a valid example, a data field that names a topic parameter the subscription fixes (the
      scheduler follows only `camera_service/status` and `camera/cam0/...`) set to that value, so the
      data agrees with the topic (an invalid one keeps its bad value: that is what it is about).

    Changed as text, one field each, so the rest of the bytes (a duplicate key, a huge integer) stays.
    """
    from fgc_common.clock import rfc3339_ms
    from fgc_common.schemas import InvalidMessage, instant_ms

    kind = registry.kind(event_type)
    try:
        doc: Any = json.loads(payload)
    except ValueError:
        return payload
    if not isinstance(doc, dict):
        return payload
    out = payload
    when = doc.get("time")
    if kind.expiry_s and doc.get("type") == kind.type and isinstance(when, str):
        try:
            instant_ms(when)
        except InvalidMessage:
            pass
        else:
            out = _replace_string(out, "time", when, rfc3339_ms())
    data = doc.get("data") if valid else None
    for name, value in params.items():
        given = data.get(name) if isinstance(data, dict) else None
        if isinstance(given, str) and given != value:
            out = _replace_string(out, name, given, value)
    return out


def _replace_string(payload: bytes, key: str, old: str, new: str) -> bytes:
    pattern = re.compile(rb'("' + re.escape(key.encode()) + rb'"\s*:\s*)' + re.escape(json.dumps(old).encode()))
    return pattern.sub(lambda m: m.group(1) + json.dumps(new).encode(), payload, count=1)
