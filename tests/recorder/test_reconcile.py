"""The catalog reconciled from the output directory's sidecars: a CamEvent the broker never delivered is
found, flagged reconciled, never doubled; `fgc recorder verify` finds missing and altered files."""

from __future__ import annotations

import json
import sqlite3

import pytest
from typer.testing import CliRunner

from encoder_worker.outbox import sha256, store_frame
from fgc_common.config import load_config
from fgc_common.envelope import make_envelope
from recorder import query
from recorder.cli import app
from recorder.config import RecorderSettings
from recorder.service import Recorder
from tests.harness.wait import wait_until

from .helpers import raw, stored

pytestmark = pytest.mark.integration
SRC = "fgc/rig1/encoder_worker_t"


def sidecar(data_dir, cid: str, label: str, unix_ms: int, pixels: bytes) -> dict:
    def build(s, jxl_sha):
        d = stored(cid, label, unix_ms, size=len(pixels))
        d.update(path=str(s.jxl), sha256=jxl_sha, source_sha256=sha256(pixels), sidecar=str(s.sidecar))
        return make_envelope(SRC, "fgc.image.stored.v1", d, 1)

    return store_frame(data_dir, label, unix_ms, cid, sha256(pixels), b"JXL" + pixels, None, build).envelope


def catalog(db) -> dict[str, tuple[str, int]]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = conn.execute("SELECT capture_id, id, reconciled FROM events WHERE type = 'fgc.image.stored.v1'")
        return {cid: (eid, rec) for cid, eid, rec in rows}
    finally:
        conn.close()


def test_sidecars_fill_the_catalog_once_and_verify_checks_the_files(rig_config, tmp_path, probe):
    data = tmp_path / "data"
    cfg_path = rig_config(recorder={"reconcile_s": 0.3, "gap_grace_ms": 0})
    envs = [sidecar(data, f"cap{i}", "cam0", 1_700_000_000_000 + i, b"p%d" % i) for i in range(3)]
    r = Recorder(load_config("recorder", RecorderSettings, cfg_path))
    r.start()
    try:
        probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
        wait_until(lambda: len(catalog(r.store.path)) == 3, what="three CamEvents from their sidecars")
        assert all(rec == 1 for _, rec in catalog(r.store.path).values())
        assert {eid for eid, _ in catalog(r.store.path).values()} == {e["id"] for e in envs}
        # the announcement arriving late is the same event: dropped, not doubled
        probe.send_raw("fgc/rig1/image/cam0/stored", raw(envs[0]))
        later = sidecar(data, "cap9", "cam1", 1_700_000_000_009, b"late")  # written while it runs
        wait_until(lambda: "cap9" in catalog(r.store.path), what="a sidecar written later, on the next pass")
        probe.send_raw("fgc/rig1/image/cam1/stored", raw(later))
        wait_until(lambda: r.counters.duplicates >= 2, what="the two live copies dropped as duplicates")
        assert len(catalog(r.store.path)) == 4
        caps = {c.capture_id: c for c in query.captures(query.connect(r.store.path))}
        assert sorted(caps["cap0"].files) == ["cam0"]
    finally:
        r.stop()
    runner = CliRunner()
    args = ["--config", str(cfg_path), "verify"]
    ok = runner.invoke(app, args)
    assert ok.exit_code == 0, ok.output
    assert "4 ok" in ok.output
    (data / "cam0" / "1700000000001.jxl").write_bytes(b"tampered")
    (data / "cam0" / "1700000000002.jxl").unlink()
    bad = runner.invoke(app, args)
    assert bad.exit_code == 1
    assert "altered   cam0/1700000000001.jxl" in bad.output and "missing   cam0/1700000000002.jxl" in bad.output
    assert "2 ok" in bad.output
    json.dumps(caps["cap0"].to_dict())


def test_a_corrupt_sidecar_is_rejected_and_reported_by_the_recorder(rig_config, tmp_path, probe):
    (tmp_path / "data" / "cam0").mkdir(parents=True)
    (tmp_path / "data" / "cam0" / "1700000000000.json").write_bytes(b'{"half": ')
    r = Recorder(load_config("recorder", RecorderSettings, rig_config(recorder={"reconcile_s": 0})))
    r.start()
    try:
        err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["service"] == "recorder", timeout=20)[0]
        assert err.data["code"] == "input.malformed_json" and err.data["message"].startswith("sidecar: ")
        rows = query.rejected(query.connect(r.store.path))
        assert [x["topic"] for x in rows] == ["fgc/rig1/image/cam0/stored"]
    finally:
        r.stop()
