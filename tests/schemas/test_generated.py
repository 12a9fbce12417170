"""Every file derived from the registry is current, and the tables it holds are well formed."""

from __future__ import annotations

import json

from fgc_common import codegen, registry


def test_every_generated_file_is_current():
    assert codegen.stale() == [], "stale generated files: run `make generate`"


def test_every_event_type_constant_has_exactly_one_channel():
    assert sorted(str(t) for t in registry.EventType) == sorted(k.type for k in registry.EVENTS)
    assert len({k.type for k in registry.EVENTS}) == len(registry.EVENTS)


def test_error_codes_are_unique_described_and_enumerated_by_the_error_schema():
    codes = [str(c) for c in registry.ERRORS]
    assert len(codes) == len(set(codes))
    assert all(c.summary and c.raised_by for c in registry.ERRORS)
    schema = json.loads((codegen.REPO / codegen.ERROR_SCHEMA).read_text())
    assert schema["properties"]["code"]["enum"] == codes


def test_the_cpp_header_names_every_type_and_code():
    header = codegen.render_cpp_header()
    for k in registry.EVENTS:
        assert f'"{k.type}", "{k.topic}", {k.qos}, {"true" if k.retain else "false"}' in header
    for c in registry.ERRORS:
        assert f'= "{c}";' in header


def test_an_unknown_code_fails_the_publishers_own_validation():
    from fgc_common.schemas import InvalidMessage, store

    try:
        store().validate_data("fgc.error.v1", {"service": "scheduler", "code": "scheduler.oops", "message": "m"})
    except InvalidMessage as exc:
        assert exc.code == "input.invalid_data"
    else:
        raise AssertionError("an unlisted error code validated")
