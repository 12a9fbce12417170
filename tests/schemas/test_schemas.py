"""The contracts themselves: every schema is valid, every example passes or fails as labelled,
the AsyncAPI document is current with the registry and every reference in it resolves."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from jsonschema import Draft7Validator, Draft202012Validator

from fgc_common import registry
from fgc_common.schemas import InvalidMessage, SchemaStore
from fgc_contracts import asyncapi

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"
EXAMPLES = sorted((SCHEMAS / "examples").glob("*/*.json"))
STORE = SchemaStore(SCHEMAS)


def test_every_registered_type_has_a_schema_and_examples_both_ways():
    for k in registry.EVENTS:
        assert (SCHEMAS / k.schema_file).is_file(), k.type
        names = [p.name for p in (SCHEMAS / "examples" / k.type).glob("*.json")]
        assert any(n.startswith("valid-") for n in names), f"{k.type} has no valid example"
        assert any(n.startswith("invalid-") for n in names), f"{k.type} has no invalid example"


def test_no_schema_without_a_registry_entry():
    files = {p.name.removesuffix(".json") for p in (SCHEMAS / "events").glob("*.json")}
    assert files == set(registry.BY_TYPE)


@pytest.mark.parametrize(
    "path", sorted((SCHEMAS / "events").glob("*.json")) + [SCHEMAS / "envelope.json"], ids=lambda p: p.name
)
def test_schema_is_valid_2020_12_and_uses_draft7_keywords_only(path: Path):
    schema = json.loads(path.read_text())
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    Draft202012Validator.check_schema(schema)
    # the C++ camera-service validates with valijson (draft 7): the same documents must mean the same there
    Draft7Validator.check_schema({k: v for k, v in schema.items() if k != "$schema"})
    assert path.name == "envelope.json" or schema["$id"] == f"urn:fgc:schema:{path.stem}"


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_example_passes_or_fails_as_labelled(path: Path):
    payload = path.read_bytes()
    if path.name.startswith("valid-"):
        env = STORE.parse(payload)
        if path.parent.name != "envelope":
            assert env["type"] == path.parent.name
    else:
        with pytest.raises(InvalidMessage):
            STORE.parse(payload)


def test_asyncapi_is_current_with_the_registry():
    assert (SCHEMAS / "asyncapi.yaml").read_text() == asyncapi.render(), (
        "schemas/asyncapi.yaml is stale: run `python -m fgc_contracts.asyncapi > schemas/asyncapi.yaml`"
    )


def _refs(node, trail=""):
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "$ref":
                yield trail, value
            else:
                yield from _refs(value, f"{trail}/{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _refs(value, f"{trail}/{i}")


def _pointer(doc, pointer: str):
    for part in [p for p in pointer.split("/") if p]:
        doc = doc[part.replace("~1", "/").replace("~0", "~")]
    return doc


def test_every_asyncapi_reference_resolves():
    doc = yaml.safe_load((SCHEMAS / "asyncapi.yaml").read_text())
    assert doc["asyncapi"].startswith("3.")
    refs = list(_refs(doc))
    assert len(refs) >= 3 * len(registry.EVENTS)
    for where, ref in refs:
        file_part, _, pointer = ref.partition("#")
        target = doc if not file_part else json.loads((SCHEMAS / file_part).read_text())
        try:
            _pointer(target, pointer)
        except (KeyError, IndexError, TypeError):
            pytest.fail(f"{where}: $ref {ref!r} does not resolve")
    # and every channel carries its registry QoS and retain flag
    for k in registry.EVENTS:
        op = doc["operations"][f"send_{asyncapi.channel_id(k.type)}"]
        assert op["bindings"]["mqtt"]["qos"] == k.qos
        assert op["bindings"]["mqtt"]["retain"] == k.retain
        assert doc["channels"][asyncapi.channel_id(k.type)]["address"] == k.topic


def test_topic_templates_and_filters():
    frame = registry.kind("fgc.camera.frame.v1")
    assert frame.topic_for("rig1", label="cam0") == "fgc/rig1/camera/cam0/frame"
    assert frame.filter_for("rig1") == "fgc/rig1/camera/+/frame"
    assert registry.kind("fgc.camera.trigger.v1").filter_for("r") == "fgc/r/camera/cmd/trigger"
