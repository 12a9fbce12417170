"""The compiled validator (jsonschema-rs) decides and jsonschema words the refusal: the two must give
the same verdict on every document, or a message one accepts would be refused by the other's wording
(or, worse, accepted where the contract says no). Checked on every schema example and on documents
mutated anywhere in their tree, with values aimed at the schemas' edges (patterns with `$`, lengths,
ranges, int/float/bool, non-ASCII digits)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fgc_common import registry
from fgc_common.schemas import CompiledSchema, store

EXAMPLES = Path(__file__).resolve().parents[2] / "schemas" / "examples"
TYPES = sorted(k.type for k in registry.EVENTS)


def _examples() -> list[tuple[str, dict]]:
    out = []
    for path in sorted(EXAMPLES.glob("*/*.json")):
        out.append((path.parent.name, json.loads(path.read_text())))
    return out


def _verdicts(compiled: CompiledSchema, document: Any) -> tuple[bool, bool]:
    return compiled.fast.is_valid(document), not any(compiled.wording.iter_errors(document))


@pytest.mark.parametrize(("folder", "example"), _examples(), ids=lambda v: v if isinstance(v, str) else "")
def test_examples_get_the_same_verdict(folder: str, example: dict) -> None:
    envelope = store().compiled()
    fast, wording = _verdicts(envelope, example)
    assert fast == wording, f"{folder}: envelope verdicts differ (compiled {fast}, jsonschema {wording})"
    if folder != "envelope" and isinstance(example.get("data"), dict | list | str | int | float | None):
        fast, wording = _verdicts(store().compiled(folder), example.get("data"))
        assert fast == wording, f"{folder}: data verdicts differ (compiled {fast}, jsonschema {wording})"


edge_scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**63 - 1)
    | st.sampled_from([0, -1, 1, 32, 33, 64, 65, 100, 1000, 65535, 65536, 2**31, 2**53 + 1])
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.sampled_from([0.0, -0.0, 0.5, 1.0, 90.0, 90.000001, -180.0, 1e300])
    | st.text(max_size=70)
    | st.sampled_from(
        ["cam0\n", "cam0", "CAM0", "cam-0", "a" * 32, "a" * 33, "a" * 64, "a" * 65, "\u0663", "cam\u0660", "", " "]
        + ["2026-12-13T02:45:40.123Z", "2026-12-13T02:45:40.123Z\n", "fgc.motor.telemetry.v1", "fgc/rig1/x"]
        + ["urn:fgc:schema:fgc.motor.telemetry.v1", "0" * 64, "0" * 64 + "\n", "F" * 64]
    )
)
json_values = st.recursive(
    edge_scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=6,
)


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(value, dict):
        for key, item in value.items():
            out += _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            out += _paths(item, (*prefix, i))
    return out


@st.composite
def mutated(draw: st.DrawFn) -> tuple[str, Any]:
    """(type, envelope): a valid example with values replaced, removed or added anywhere in its tree."""
    event_type = draw(st.sampled_from(TYPES))
    valid = sorted((EXAMPLES / event_type).glob("valid-*.json"))
    doc = copy.deepcopy(json.loads(draw(st.sampled_from(valid)).read_text()))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_paths(doc)))
        if not path:
            continue
        parent = doc
        for step in path[:-1]:
            parent = parent[step]
        action = draw(st.sampled_from(["set", "set", "drop", "add"]))
        if action == "set":
            parent[path[-1]] = draw(json_values)
        elif action == "drop":
            parent.pop(path[-1])
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(json_values)
    return event_type, doc


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=mutated())
def test_mutated_documents_get_the_same_verdict(case: tuple[str, Any]) -> None:
    event_type, doc = case
    fast, wording = _verdicts(store().compiled(), doc)
    assert fast == wording, f"envelope verdicts differ on {doc!r}"
    if isinstance(doc, dict) and "data" in doc:
        fast, wording = _verdicts(store().compiled(event_type), doc["data"])
        assert fast == wording, f"{event_type} data verdicts differ on {doc['data']!r}"
