"""Each wire limit, identifier rule and enumeration is written once, in fgc_common.registry: the schemas
bundle its `$defs`, the C++ header carries its constants, and every Python reader takes it from there."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path
from typing import get_args

import numpy as np
import pytest

from fgc_common import registry
from fgc_common.schemas import InvalidMessage, ecma_pattern, store
from fgc_contracts import codegen
from fgc_contracts.camera_config import PixelFormat

REPO = Path(__file__).resolve().parents[2]
SCHEMAS = REPO / "schemas"


def _refs(schema: object) -> set[str]:
    return set(re.findall(r'"\$ref": "#/\$defs/(\w+)"', json.dumps(schema)))


@pytest.mark.parametrize("path", sorted((SCHEMAS / "events").glob("*.json")), ids=lambda p: p.stem)
def test_every_shared_definition_a_schema_uses_is_the_registrys_own(path: Path):
    schema = json.loads(path.read_text())
    shared = registry.shared_defs()
    for name in _refs(schema) & set(shared):
        assert schema["$defs"][name] == shared[name], f"{path.name}: $defs/{name} differs from the registry"


def test_no_event_schema_spells_an_identifier_pattern_itself():
    patterns = {i.pattern for i in registry.IDENTIFIERS}
    for path in sorted((SCHEMAS / "events").glob("*.json")):
        schema = json.loads(path.read_text())
        props = json.dumps(schema.get("properties", {}))
        assert not any(json.dumps(p)[1:-1] in props for p in patterns), f"{path.name} writes a pattern by hand"


def test_the_identifier_rules_hold_in_the_schemas_as_in_the_registry():
    s = store()
    base = json.loads((SCHEMAS / "examples" / "fgc.camera.frame.v1").glob("valid-*.json").__next__().read_text())
    data = base["data"]
    s.validate_data("fgc.camera.frame.v1", {**data, "label": "a" * registry.LABEL.max_len})
    for bad in ("a" * (registry.LABEL.max_len + 1), "cam 0", "cam0\n", ""):
        with pytest.raises(InvalidMessage):
            s.validate_data("fgc.camera.frame.v1", {**data, "label": bad})
    with pytest.raises(InvalidMessage):
        s.validate_data("fgc.camera.frame.v1", {**data, "pixel_format": "Mono12"})
    assert ecma_pattern(registry.CAPTURE_ID_PATTERN).search("x" * 64)
    assert not ecma_pattern(registry.CAPTURE_ID_PATTERN).search("x" * 65)


def test_the_error_schemas_bounds_are_the_truncation_of_both_languages():
    props = json.loads((SCHEMAS / "events" / "fgc.error.v1.json").read_text())["properties"]
    assert props["message"]["maxLength"] == registry.ERROR_MESSAGE_CHARS
    assert props["topic"]["maxLength"] == props["input"]["maxLength"] == registry.ERROR_FIELD_CHARS
    header = codegen.render_cpp_header()
    assert f"kErrorMessageChars = {registry.ERROR_MESSAGE_CHARS};" in header
    assert f"kErrorFieldChars = {registry.ERROR_FIELD_CHARS};" in header


def test_a_long_error_is_truncated_to_what_the_schema_takes():
    from fgc_testing.fakebus import FakeBroker, FakeBus

    broker = FakeBroker()
    bus = FakeBus(broker, "rig1", "scheduler")
    bus.start()
    try:
        bus.error(registry.ErrorCode.SCHEDULER_INTERNAL, "m" * 5000, topic="t" * 5000, input=b"i" * 5000)
        (sent,) = broker.sent_by("scheduler", registry.EventType.ERROR)
    finally:
        bus.stop()
    data = sent.envelope["data"]
    assert len(data["message"]) == registry.ERROR_MESSAGE_CHARS
    assert len(data["topic"]) == len(data["input"]) == registry.ERROR_FIELD_CHARS


def test_pixel_formats_are_the_registrys_in_the_config_model_and_the_encoder():
    from encoder_worker.encode import BITS
    from encoder_worker.spool import FORMATS

    assert get_args(PixelFormat) == tuple(registry.PIXEL_FORMATS)
    assert set(FORMATS) == set(BITS) == set(registry.PIXEL_FORMATS)
    for name, (dtype, samples) in FORMATS.items():
        assert np.dtype(dtype).itemsize * samples == registry.PIXEL_FORMATS[name], name


def test_motor_reject_causes_are_a_schema_enum():
    schema = json.loads((SCHEMAS / "events" / "fgc.motor.event.v1.json").read_text())
    assert schema["$defs"]["motor_reject_cause"]["enum"] == [str(c) for c in registry.MotorRejectCause]
    with pytest.raises(InvalidMessage):
        store().validate_data("fgc.motor.event.v1", {"kind": "rejected", "cause": "link down"})


def test_the_status_channel_is_published_as_the_registry_says():
    from fgc_common import bus_base

    assert (bus_base.STATUS.qos, bus_base.STATUS.retain) == (1, True)
    assert bus_base.STATUS is registry.kind(registry.EventType.SERVICE_STATUS)


def test_no_python_module_writes_an_identifier_pattern_or_a_limit_itself():
    """The literals live in the registry; a copy elsewhere is the drift this test exists for."""
    literals = [r"A-Za-z0-9_-]{1,", 'b"FGCSPL01"']
    hits = subprocess.run(
        ["git", "grep", "-n", "-F", *(x for lit in literals for x in ("-e", lit)), "--", "services/*.py"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
    ).stdout.splitlines()
    allowed = ("services/fgc_common/registry.py:",)
    assert [h for h in hits if not any(a in h for a in allowed)] == []
