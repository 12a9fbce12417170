"""Validation of envelopes and event data against the JSON Schemas in schemas/ (the single source)."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from jsonschema import Draft202012Validator, ValidationError

from . import registry
from .registry import ErrorCode

MAX_PAYLOAD_BYTES = 64 * 1024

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


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON")


def _reject_non_finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text} is out of range")
    return value


def loads_strict(payload: bytes | bytearray | str) -> Any:
    """json.loads that refuses NaN, Infinity and overflowing numbers (Python accepts them by default)."""
    return json.loads(payload, parse_constant=_reject_constant, parse_float=_reject_non_finite)


@dataclass
class SchemaStore:
    """Loads every schema once and validates envelopes and data by event type."""

    schema_dir: Path

    def __post_init__(self) -> None:
        self.schema_dir = Path(self.schema_dir)
        self.envelope_schema = self._load(self.schema_dir / "envelope.json")
        self._envelope = Draft202012Validator(self.envelope_schema)
        self._schemas: dict[str, Schema] = {}
        self._data: dict[str, Draft202012Validator] = {}
        for kind in registry.EVENTS:
            schema = self._load(self.schema_dir / kind.schema_file)
            self._schemas[kind.type] = schema
            self._data[kind.type] = Draft202012Validator(schema)

    @staticmethod
    def _load(path: Path) -> Schema:
        with open(path, encoding="utf-8") as f:
            schema: Schema = json.load(f)
        Draft202012Validator.check_schema(schema)
        return schema

    def data_schema(self, event_type: str) -> Schema:
        return self._schemas[event_type]

    def validate_envelope(self, envelope: Any) -> None:
        errors = sorted(self._envelope.iter_errors(envelope), key=lambda e: list(e.path))
        if errors:
            raise InvalidMessage(ErrorCode.INPUT_INVALID_ENVELOPE, "envelope: " + _describe(errors[0]))
        event_type = envelope["type"]
        if event_type not in self._data:
            raise InvalidMessage(ErrorCode.INPUT_UNKNOWN_TYPE, f"unknown event type {event_type!r}")
        if envelope["dataschema"] != f"urn:fgc:schema:{event_type}":
            raise InvalidMessage(
                ErrorCode.INPUT_INVALID_ENVELOPE,
                f"envelope: dataschema {envelope['dataschema']!r} does not match type {event_type!r}",
            )

    def validate_data(self, event_type: str, data: Any, *, strict: bool = False) -> None:
        """InvalidMessage naming the first problem. strict: also refuse top-level fields the schema
        does not name (for a sender, which must not invent fields; receivers ignore unknown ones)."""
        validator = self._data.get(event_type)
        if validator is None:
            raise InvalidMessage(ErrorCode.INPUT_UNKNOWN_TYPE, f"unknown event type {event_type!r}")
        where = _non_finite(data)
        if where is not None:  # jsonschema's number checks let NaN through; JSON has no such number
            raise InvalidMessage(
                ErrorCode.INPUT_INVALID_DATA, f"{event_type} data: {where[0]}: {where[1]!r} is not a finite number"
            )
        if strict:
            validator = Draft202012Validator({**self._schemas[event_type], "additionalProperties": False})
        errors = sorted(validator.iter_errors(data), key=lambda e: list(e.path))
        if errors:
            raise InvalidMessage(ErrorCode.INPUT_INVALID_DATA, f"{event_type} data: " + _describe(errors[0]))

    def validate_event(self, envelope: Any) -> None:
        self.validate_envelope(envelope)
        self.validate_data(envelope["type"], envelope["data"])

    def parse(self, payload: bytes | bytearray, max_bytes: int = MAX_PAYLOAD_BYTES) -> dict[str, Any]:
        """Bytes off the wire -> a validated envelope, or InvalidMessage naming the problem."""
        if len(payload) > max_bytes:
            raise InvalidMessage(ErrorCode.INPUT_TOO_LARGE, f"payload of {len(payload)} bytes exceeds {max_bytes}")
        try:
            envelope = loads_strict(payload)
        except (ValueError, UnicodeDecodeError) as exc:
            raise InvalidMessage(ErrorCode.INPUT_MALFORMED_JSON, f"malformed JSON: {exc}") from None
        if not isinstance(envelope, dict):
            raise InvalidMessage(ErrorCode.INPUT_INVALID_ENVELOPE, "envelope: not a JSON object", document=envelope)
        try:
            self.validate_event(envelope)
        except InvalidMessage as exc:
            exc.document = envelope
            raise
        return envelope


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


def _describe(error: ValidationError) -> str:
    where = "/".join(str(p) for p in error.absolute_path) or "(root)"
    return f"{where}: {error.message}"[:1000]


@lru_cache(maxsize=4)
def store(schema_dir: str | None = None) -> SchemaStore:
    return SchemaStore(Path(schema_dir) if schema_dir else default_schema_dir())
