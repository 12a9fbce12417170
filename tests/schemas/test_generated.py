"""Every file derived from the registry is current, and the tables it holds are well formed."""

from __future__ import annotations

import json
import re

from fgc_common import registry
from fgc_contracts import codegen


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


def test_doc_tables_are_regions_rendered_from_the_code_and_a_hand_edit_is_stale(tmp_path, monkeypatch):
    events = (codegen.REPO / "docs" / "events.md").read_text()
    for k in registry.EVENTS:
        assert f"| {k.type} |" in events
    for c in registry.ERRORS:
        assert f"| `{c}` |" in events
    from scheduler.transitions import EDGES

    scheduler_doc = (codegen.REPO / "docs" / "scheduler.md").read_text()
    assert all(f"| {e.trigger.value} | {e.target.value} |" in scheduler_doc for e in EDGES)
    # a copy of the repository's docs with one cell edited by hand is reported stale
    (tmp_path / "docs").mkdir()
    for rel in (t for t in codegen.TARGETS if t.startswith("docs/")):
        (tmp_path / rel).write_text((codegen.REPO / rel).read_text())
    edited = (tmp_path / "docs" / "scheduler.md").read_text().replace("| boot | boot_done |", "| boot | booted |")
    (tmp_path / "docs" / "scheduler.md").write_text(edited)
    stale = [rel for rel in codegen.stale(tmp_path) if rel.startswith("docs/")]
    assert stale == ["docs/scheduler.md"]


def test_a_doc_without_its_region_markers_is_an_error(tmp_path, monkeypatch):
    import pytest

    monkeypatch.setattr(codegen, "REPO", tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "x.md").write_text("no markers here\n")
    with pytest.raises(ValueError, match=re.escape("no <!-- generated:t --> ... <!-- /generated:t --> region")):
        codegen.render_regions("docs/x.md", {"t": lambda: "table\n"})()
