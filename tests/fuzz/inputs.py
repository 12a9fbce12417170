"""Hostile and merely odd MQTT messages for the fuzz tests: schema examples mutated field by field,
every poison class of docs/events.md (deep nesting, size, non-UTF-8, duplicate keys, bad times, huge
and non-finite numbers, unknown and misplaced types, retained copies) and plain random bytes."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hypothesis import strategies as st

from fgc_common import registry
from fgc_common.bus_base import BusBase
from fgc_common.schemas import MAX_PAYLOAD_BYTES, store
from fgc_testing.fakebus import FakePublishInfo, Message

EXAMPLES = Path(__file__).resolve().parents[2] / "schemas" / "examples"
RIG = "rig1"


def _valid_examples() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for k in registry.EVENTS:
        out[k.type] = [json.loads(p.read_text()) for p in sorted((EXAMPLES / k.type).glob("valid-*.json"))]
    return out


VALID = _valid_examples()


def topic_of(env: dict) -> str:
    k = registry.kind(env["type"])
    data = env.get("data") or {}
    params = {p: str(data.get(p, "cam0" if p == "label" else "svc")) for p in k.params}
    return k.topic_for(RIG, **params)


json_scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.sampled_from([2**63, -(2**63) - 1, 2**64, 10**30, 9_223_372_036_854_775_807, 0, -1])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=24)
    | st.sampled_from(["cam0\n", "2026-13-01T00:00:00.000Z", "0000-01-01T00:00:00.000Z", "../x", "", "\ud800"])
)
json_values = st.recursive(
    json_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
bad_times = st.sampled_from(
    ["2026-13-01T00:00:00.000Z", "0000-01-01T00:00:00.000Z", "2026-12-13T02:45:40.123Z\n", "2026-02-30T00:00:00.000Z"]
)


@st.composite
def mutated_envelope(draw, types=None) -> tuple[str, bytes]:
    """(topic, payload): a valid example with a few fields replaced, removed or added."""
    choices = sorted(types or VALID)
    event_type = draw(st.sampled_from(choices))
    env = json.loads(json.dumps(draw(st.sampled_from(VALID[event_type]))))
    topic = topic_of(env)
    for _ in range(draw(st.integers(0, 3))):
        target = env["data"] if draw(st.booleans()) and isinstance(env.get("data"), dict) else env
        keys = sorted(target)
        action = draw(st.sampled_from(["set", "drop", "add", "time"]))
        if action == "set" and keys:
            target[draw(st.sampled_from(keys))] = draw(json_values)
        elif action == "drop" and keys:
            target.pop(draw(st.sampled_from(keys)))
        elif action == "add":
            target[draw(st.text(max_size=8))] = draw(json_values)
        else:
            env["time"] = draw(bad_times)
    text = json.dumps(env, allow_nan=True, ensure_ascii=draw(st.booleans()))
    if draw(st.integers(0, 9)) == 0:  # the same key twice
        text = text.replace("{", '{"id": "dup", ', 1)
    return topic, text.encode("utf-8", "surrogatepass")


@st.composite
def poison(draw) -> bytes:
    kind = draw(st.sampled_from(["deep", "large", "bytes", "corrupt", "truncate", "json"]))
    if kind == "deep":
        n = draw(st.sampled_from([31, 32, 33, 100, 20_000]))
        return b"[" * n + b"]" * n
    if kind == "large":
        n = draw(st.sampled_from([MAX_PAYLOAD_BYTES - 1, MAX_PAYLOAD_BYTES, MAX_PAYLOAD_BYTES + 1]))
        return b'"' + b"x" * (n - 2) + b'"'
    if kind == "bytes":
        return draw(st.binary(max_size=300))
    _, payload = draw(mutated_envelope())
    if kind == "corrupt" and payload:
        i = draw(st.integers(0, len(payload) - 1))
        return payload[:i] + bytes([draw(st.integers(0, 255))]) + payload[i + 1 :]
    if kind == "truncate":
        return payload[: draw(st.integers(0, len(payload)))]
    return json.dumps(draw(json_values), allow_nan=True).encode("utf-8", "surrogatepass")


@st.composite
def messages(draw, types=None, topics: list[str] | None = None) -> tuple[str, bytes, bool]:
    """(topic, payload, retained) for a consumer subscribed to `topics` (default: a valid example's own)."""
    if draw(st.integers(0, 3)) == 0:
        payload = draw(poison())
        topic = draw(st.sampled_from(topics)) if topics else topic_of(draw(st.sampled_from(VALID[sorted(VALID)[0]])))
    else:
        topic, payload = draw(mutated_envelope(types))
        if topics and (topic not in topics or draw(st.integers(0, 4)) == 0):
            topic = draw(st.sampled_from(topics))
    return topic, payload, draw(st.integers(0, 5)) == 0


def raw_message(topic: str, payload: bytes, retained: bool, mid: int = 1) -> Message:
    """A delivered message, with the attributes of paho's MQTTMessage that the bus reads."""
    return Message(topic, payload, qos=1, retain=retained, mid=mid)


@dataclass
class Sent:
    topic: str
    envelope: dict


class RecordingBus(BusBase):
    """The shared bus logic of every transport (validation, envelopes, error events) with the broker
    replaced by a list: each fed message goes through the same dispatch as one paho delivers."""

    def __init__(self, service: str, **kwargs):
        super().__init__(RIG, service, **kwargs)
        self.sent: list[Sent] = []
        self.acked: list[int] = []

    def publish_raw(self, topic, payload, *, qos=1, retain=False, wait_s=None, expiry_s=None):
        env = json.loads(payload)
        store().validate_event(env)  # everything a service publishes must be valid, errors included
        self.sent.append(Sent(topic, env))
        return FakePublishInfo(0)

    def ack(self, msg) -> None:
        self.acked.append(msg.mid)

    def feed(self, topic: str, payload: bytes, retained: bool, mid: int = 1) -> None:
        self._dispatch(raw_message(topic, payload, retained, mid))

    def errors(self) -> list[dict]:
        return [s.envelope["data"] for s in self.sent if s.envelope["type"] == registry.EventType.ERROR]

    def of_type(self, event_type: str) -> list[dict]:
        return [s.envelope["data"] for s in self.sent if s.envelope["type"] == event_type]


def service_config(table: str, settings):
    from fgc_common.config import BrokerSettings, LoggingSettings, RigSettings, ServiceConfig

    return ServiceConfig(
        Path(f"{table}.toml"), RigSettings(name=RIG), BrokerSettings(), LoggingSettings(), settings, table
    )
