"""Validation of envelopes and event data against the JSON Schemas in schemas/ (the single source).

`SchemaStore.parse` is the one poison-proof path from wire bytes to a validated envelope for every
Python consumer: size, UTF-8, nesting depth (checked before json.loads recurses), duplicate keys,
numbers JSON or SQLite/C++ cannot hold, the envelope and data schemas (patterns matched the way
ECMAScript/valijson match them), and a `time` that is a real instant. `check_channel` adds what only
the delivery knows: the topic the event came on and whether it came from the broker's retained store.
Every refusal is an InvalidMessage whose `code` is the fgc.error code to report.

Two validators read the same schemas: a compiled one (jsonschema-rs, ~1 µs for a telemetry event)
decides, and the pure-Python `jsonschema` words the refusal, so it runs only for a message that
failed (~150 µs per event if it ran for every one: three hops of every telemetry event, the
recorder's whole ingest budget). Both follow draft 2020-12 and match patterns as ECMAScript does
(Rust's regex `$` is end of input, like Python's `\\Z`); tests/schemas/test_validators_agree.py holds them to
the same verdict on every example and on generated documents.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache
from pathlib import Path
from typing import Any

import jsonschema_rs
from jsonschema import Draft202012Validator, ValidationError, validators

from . import registry
from .registry import ErrorCode

MAX_PAYLOAD_BYTES = registry.MAX_PAYLOAD_BYTES  # re-exported: every reader imports the limits from here
MAX_DEPTH = registry.MAX_JSON_DEPTH
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1  # what SQLite INTEGER and C++ int64_t hold
_MAX_INT_DIGITS = 20  # a longer literal cannot be an int64 (and int() of a huge one is slow)

Schema = dict[str, Any]  # a JSON Schema document as loaded


def default_schema_dir() -> Path:
    env = os.environ.get("FGC_SCHEMA_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "schemas"


class InvalidMessage(ValueError):
    """A message that must be rejected; `code` is the fgc.error code to report."""

    def __init__(self, code: str, message: str, document: Any = None):
        super().__init__(message)
        self.code = str(code)  # a plain str also when given an ErrorCode member
        self.document = document  # the decoded payload, when it got that far (None otherwise)


# ---- JSON that every consumer can hold ---------------------------------------------------------

_TOKENS = re.compile(rb'[\\"\[\]{}]')


def too_deep(data: bytes, limit: int = MAX_DEPTH) -> bool:
    """True if arrays/objects nest deeper than limit (brackets inside strings do not count).

    Runs before json.loads, whose C scanner recurses once per level (a 20 000-level array is a
    RecursionError, not a ValueError). Linear in the payload; most messages take the first return.
    """
    if data.count(b"[") + data.count(b"{") <= limit:
        return False
    depth, in_string, skip = 0, False, -1
    for m in _TOKENS.finditer(data):
        pos = m.start()
        if pos == skip:  # the character after a backslash inside a string
            continue
        c = data[pos]
        if in_string:
            if c == 0x5C:  # backslash
                skip = pos + 1
            elif c == 0x22:
                in_string = False
        elif c == 0x22:
            in_string = True
        elif c in (0x5B, 0x7B):
            depth += 1
            if depth > limit:
                return True
        else:
            depth -= 1
    return False


def _reject_constant(name: str) -> float:
    raise InvalidMessage(ErrorCode.INPUT_MALFORMED_JSON, f"{name} is not valid JSON")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise InvalidMessage(ErrorCode.INPUT_NUMBER_OUT_OF_RANGE, f"number {text[:40]} is out of range")
    return value


def _int64(text: str) -> int:
    digits = len(text) - (text[0] == "-")
    value = int(text) if digits <= _MAX_INT_DIGITS else None
    if value is None or not INT64_MIN <= value <= INT64_MAX:
        raise InvalidMessage(ErrorCode.INPUT_NUMBER_OUT_OF_RANGE, f"integer {text[:40]} does not fit in 64 bits")
    return value


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise InvalidMessage(ErrorCode.INPUT_DUPLICATE_KEY, f"duplicate key {key[:64]!r}")
            seen.add(key)
    return out


_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]")
# Where a number could leave int64 or a double, or is not JSON at all: 19 digits in a row (int64 holds
# 18 of any value), an exponent of 3 digits, NaN/Infinity. Without any of them every number is safe and
# the per-number Python hooks of loads_strict can be skipped; with one (or a string that merely looks
# so) they run. Found with translate + find (~1 µs for a telemetry event; a regex takes ~15).
_DIGITS_AS_9 = bytes.maketrans(b"0123456789E+", b"9999999999e-")


def _number_risk(raw: bytes) -> bool:
    if b"NaN" in raw or b"Infinity" in raw:
        return True
    shape = raw.translate(_DIGITS_AS_9)
    return b"9" * 19 in shape or b"e999" in shape or b"e-999" in shape


# made once: json.loads with any keyword builds a new JSONDecoder a call (a few % of a receive at 10,000/s)
_FAST_DECODER = json.JSONDecoder(object_pairs_hook=_unique_keys)
_CHECKED_DECODER = json.JSONDecoder(
    parse_constant=_reject_constant, parse_float=_finite_float, parse_int=_int64, object_pairs_hook=_unique_keys
)


def loads_strict(payload: bytes | bytearray | str, max_depth: int = MAX_DEPTH, *, checked_numbers: bool = False) -> Any:
    """json.loads for untrusted input: InvalidMessage (a ValueError) for anything a consumer must not take.

    Refused: non-UTF-8 bytes (json.loads would guess UTF-16/32), nesting over max_depth, NaN and
    Infinity, numbers that overflow a double, integers outside int64, duplicate keys (which of the
    two would a reader take?) and \\u escapes of lone surrogates (not encodable as UTF-8).
    checked_numbers: check every number even where none can overflow (tests compare the two paths).
    """
    if isinstance(payload, (bytes, bytearray, memoryview)):
        raw = bytes(payload)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidMessage(ErrorCode.INPUT_NOT_UTF8, f"not UTF-8: {exc}") from None
    else:
        text = payload
        raw = text.encode("utf-8", "surrogatepass")
    if too_deep(raw, max_depth):
        raise InvalidMessage(ErrorCode.INPUT_TOO_DEEP, f"arrays/objects nested deeper than {max_depth} levels")
    try:
        if not checked_numbers and not _number_risk(raw):  # no number can overflow: C parses them (~3x faster)
            value = _FAST_DECODER.decode(text)
        else:
            value = _CHECKED_DECODER.decode(text)
    except InvalidMessage:
        raise
    except (ValueError, RecursionError) as exc:
        raise InvalidMessage(ErrorCode.INPUT_MALFORMED_JSON, f"malformed JSON: {exc}") from None
    if _SURROGATE_ESCAPE.search(text):  # rare: only then is the full check worth it
        try:
            json.dumps(value, ensure_ascii=False).encode("utf-8")
        except UnicodeEncodeError:
            raise InvalidMessage(ErrorCode.INPUT_NOT_UTF8, "a \\u escape encodes a lone surrogate") from None
    return value


# ---- JSON Schema patterns, matched as ECMAScript (C++/valijson) matches them --------------------


def ecma_pattern(pattern: str) -> re.Pattern[str]:
    """A JSON Schema pattern compiled so that Python matches what ECMAScript matches.

    Python's `$` also matches before a trailing newline ("cam0\\n" passes `^[a-z0-9]+$`); ECMAScript's
    does not. Every `$` outside a character class becomes `\\Z`; \\d and \\w are ASCII-only as there.
    """
    out, i, in_class = [], 0, False
    while i < len(pattern):
        c = pattern[i]
        if c == "\\" and i + 1 < len(pattern):
            out.append(pattern[i : i + 2])
            i += 2
            continue
        if in_class:
            in_class = c != "]"
        elif c == "[":
            in_class = True
        elif c == "$":
            c = r"\Z"
        out.append(c)
        i += 1
    return re.compile("".join(out), re.ASCII)


_compiled = lru_cache(maxsize=512)(ecma_pattern)


def _pattern_keyword(validator: Any, pattern: str, instance: Any, schema: Schema) -> Iterator[ValidationError]:
    if validator.is_type(instance, "string") and not _compiled(pattern).search(instance):
        yield ValidationError(f"{instance!r} does not match {pattern!r}")


# Draft 2020-12 with the ECMAScript `pattern` (the stubs leave extend() untyped: the class is named here)
Validator: type[Draft202012Validator] = validators.extend(Draft202012Validator, {"pattern": _pattern_keyword})


_INSTANT = re.compile(r"[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}\.[0-9]{1,6}Z")


def instant_ms(rfc3339: str) -> int:
    """'2026-01-02T03:04:05.678Z' -> unix ms; InvalidMessage if it is not a real instant (month 13, year 0)."""
    # the shape first (fromisoformat alone takes many other ISO forms), then the calendar: ~1 µs, where
    # strptime took ~10 µs on every event of every hop
    try:
        if not isinstance(rfc3339, str) or _INSTANT.fullmatch(rfc3339) is None:
            raise ValueError("not YYYY-MM-DDTHH:MM:SS.fffZ")
        dt = datetime.fromisoformat(rfc3339)
    except ValueError as exc:
        reason = f"time {str(rfc3339)[:40]!r} is not an instant: {exc}"
        raise InvalidMessage(ErrorCode.INPUT_INVALID_TIME, reason) from None
    return (int(dt.timestamp()) * 1000) + dt.microsecond // 1000


@dataclass
class SchemaStore:
    """Loads every schema once and validates envelopes and data by event type."""

    schema_dir: Path

    def __post_init__(self) -> None:
        self.schema_dir = Path(self.schema_dir)
        self.envelope_schema = self._load(self.schema_dir / "envelope.json")
        self._envelope = CompiledSchema(self.envelope_schema)
        self._schemas: dict[str, Schema] = {}
        self._data: dict[str, CompiledSchema] = {}
        self._strict: dict[str, CompiledSchema] = {}  # built on first use: only senders ask for strict
        for kind in registry.EVENTS:
            schema = self._load(self.schema_dir / kind.schema_file)
            self._schemas[kind.type] = schema
            self._data[kind.type] = CompiledSchema(schema)

    @staticmethod
    def _load(path: Path) -> Schema:
        with open(path, encoding="utf-8") as f:
            schema: Schema = json.load(f)
        Draft202012Validator.check_schema(schema)
        return schema

    def data_schema(self, event_type: str) -> Schema:
        return self._schemas[event_type]

    def compiled(self, event_type: str | None = None) -> CompiledSchema:
        """The envelope's validators (None) or an event type's."""
        return self._envelope if event_type is None else self._data[event_type]

    def validate_envelope(self, envelope: Any) -> None:
        problem = self._envelope.problem(envelope)
        if problem is not None:
            raise InvalidMessage(ErrorCode.INPUT_INVALID_ENVELOPE, "envelope: " + problem)
        event_type = envelope["type"]
        if event_type not in self._data:
            raise InvalidMessage(ErrorCode.INPUT_UNKNOWN_TYPE, f"unknown event type {event_type!r}")
        if envelope["dataschema"] != f"urn:fgc:schema:{event_type}":
            raise InvalidMessage(
                ErrorCode.INPUT_INVALID_ENVELOPE,
                f"envelope: dataschema {envelope['dataschema']!r} does not match type {event_type!r}",
            )
        instant_ms(envelope["time"])

    def validate_data(self, event_type: str, data: Any, *, strict: bool = False, finite: bool = False) -> None:
        """InvalidMessage naming the first problem. strict: also refuse top-level fields the schema
        does not name (for a sender, which must not invent fields; receivers ignore unknown ones).
        finite: the caller knows the document holds no NaN or infinity (loads_strict refuses them)."""
        pair = self._data.get(event_type)
        if pair is None:
            raise InvalidMessage(ErrorCode.INPUT_UNKNOWN_TYPE, f"unknown event type {event_type!r}")
        where = None if finite else _non_finite(data)
        if where is not None:  # a schema's number checks need not see a NaN in a field they leave open
            raise InvalidMessage(
                ErrorCode.INPUT_INVALID_DATA, f"{event_type} data: {where[0]}: {where[1]!r} is not a finite number"
            )
        if strict:
            pair = self._strict.get(event_type) or self._strict.setdefault(
                event_type, CompiledSchema({**self._schemas[event_type], "additionalProperties": False})
            )
        problem = pair.problem(data)
        if problem is not None:
            raise InvalidMessage(ErrorCode.INPUT_INVALID_DATA, f"{event_type} data: " + problem)

    def validate_event(self, envelope: Any, *, finite: bool = False) -> None:
        self.validate_envelope(envelope)
        self.validate_data(envelope["type"], envelope["data"], finite=finite)

    def parse(self, payload: bytes | bytearray, max_bytes: int = MAX_PAYLOAD_BYTES) -> dict[str, Any]:
        """Bytes off the wire -> a validated envelope, or InvalidMessage naming the problem."""
        if len(payload) > max_bytes:
            raise InvalidMessage(ErrorCode.INPUT_TOO_LARGE, f"payload of {len(payload)} bytes exceeds {max_bytes}")
        envelope = loads_strict(payload)
        if not isinstance(envelope, dict):
            raise InvalidMessage(ErrorCode.INPUT_INVALID_ENVELOPE, "envelope: not a JSON object", document=envelope)
        try:
            self.validate_event(envelope, finite=True)
        except InvalidMessage as exc:
            exc.document = envelope
            raise
        return envelope


def check_channel(envelope: dict[str, Any], topic: str, retained: bool, rig: str) -> None:
    """A valid event must also belong on the topic it came on, and a retained copy only of a retained type.

    The topic must match the type's channel (a motor command on the trigger topic is acted on by
    nobody), a channel parameter in the topic must agree with the same field in the data (a frame of
    cam0 on camera/cam1/frame), and a message delivered from the broker's retained store (MQTT sets
    the retain flag only then) of a type that is never retained is a stale copy: a command or request
    published with -r would otherwise be acted on again at every reconnect.
    """
    kind = registry.kind(envelope["type"])
    match = _channel_regex(kind.topic, rig).fullmatch(topic)
    if match is None:
        raise InvalidMessage(
            ErrorCode.INPUT_TOPIC_MISMATCH,
            f"type {kind.type!r} does not belong on {topic[:200]!r} (expected {kind.topic})",
        )
    data = envelope.get("data")
    for name, value in match.groupdict().items():
        given = data.get(name) if isinstance(data, dict) else None
        if isinstance(given, str) and given != value:
            raise InvalidMessage(
                ErrorCode.INPUT_TOPIC_MISMATCH, f"data {name} {given!r} does not match the topic's {value!r}"
            )
    if retained and not kind.retain:
        raise InvalidMessage(
            ErrorCode.INPUT_RETAINED,
            f"retained copy of {kind.type!r}, a type that is never retained: a stale message, not acted on",
        )


@lru_cache(maxsize=64)
def _channel_regex(template: str, rig: str) -> re.Pattern[str]:
    parts = re.split(r"\{(\w+)\}", template)
    out = []
    for i, part in enumerate(parts):
        if i % 2 == 0:
            out.append(re.escape(part))
        elif part == "rig":
            out.append(re.escape(rig))
        else:
            out.append(f"(?P<{part}>[^/]+)")
    return re.compile("".join(out))


def _non_finite(value: Any, path: str = "(root)") -> tuple[str, float] | None:
    """(where, value) of the first NaN or infinity in a decoded document, or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return path, value
    if isinstance(value, dict):
        items: Any = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        hit = _non_finite(item, str(key) if path == "(root)" else f"{path}/{key}")
        if hit is not None:
            return hit
    return None


class CompiledSchema:
    """One schema, compiled twice: jsonschema-rs says whether a document is valid, jsonschema why not."""

    def __init__(self, schema: Schema):
        self.fast = jsonschema_rs.validator_for(schema)
        self.wording = Validator(schema)

    def problem(self, document: Any) -> str | None:
        """None if valid, else the first problem (by path) in jsonschema's words."""
        if self.fast.is_valid(document):
            return None
        errors = sorted(self.wording.iter_errors(document), key=lambda e: list(e.path))
        if not errors:  # the two disagree: refuse (the safe side) and say so; a test keeps this unreachable
            return "(root): refused by the compiled validator, accepted by jsonschema"
        return _describe(errors[0])


def _describe(error: ValidationError) -> str:
    where = "/".join(str(p) for p in error.absolute_path) or "(root)"
    return f"{where}: {error.message}"[: registry.ERROR_FIELD_CHARS]


@lru_cache(maxsize=4)
def store(schema_dir: str | None = None) -> SchemaStore:
    return SchemaStore(Path(schema_dir) if schema_dir else default_schema_dir())
