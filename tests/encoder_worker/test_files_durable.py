"""A new label directory is made durable in its parent before frames are stored in it, and a sidecar is
read only up to the event limit (a huge stranger's file under the name is taken, not read whole)."""

from __future__ import annotations

import json

import encoder_worker.files as files
import encoder_worker.outbox as outbox
from encoder_worker.outbox import read_sidecar, sha256, store_frame
from fgc_common.schemas import MAX_PAYLOAD_BYTES

from .test_outbox import builder


def record_fsyncs(monkeypatch) -> list[str]:
    """Every directory fsync_dir is asked to make durable (the real fsync still happens)."""
    seen: list[str] = []
    real = files.fsync_dir

    def spy(path):
        seen.append(str(path))
        real(path)

    monkeypatch.setattr(files, "fsync_dir", spy)
    monkeypatch.setattr(outbox, "fsync_dir", spy)
    return seen


def test_a_new_label_directory_is_fsynced_in_its_parent_before_anything_is_stored_in_it(tmp_path, monkeypatch):
    out = tmp_path / "data"
    out.mkdir()
    seen = record_fsyncs(monkeypatch)
    src = sha256(b"pixels")
    st = store_frame(out, "cam0", 1000, "cap1", src, b"JXL", None, builder("cap1", src))
    label = st.slot.jxl.parent
    assert seen == [str(out), str(label)]  # the new entry "cam0" in data/, then the frame's links in cam0/
    seen.clear()
    store_frame(out, "cam0", 2000, "cap2", sha256(b"p2"), b"JXL2", None, builder("cap2", sha256(b"p2")))
    assert seen == [str(label)]  # an existing directory: nothing more


def test_directories_made_on_the_way_are_each_fsynced_in_their_parent(tmp_path, monkeypatch):
    seen = record_fsyncs(monkeypatch)
    files.make_dirs_durable(tmp_path / "a" / "b" / "c")
    assert (tmp_path / "a" / "b" / "c").is_dir()
    assert seen == [str(tmp_path), str(tmp_path / "a"), str(tmp_path / "a" / "b")]


def test_a_sidecar_is_read_only_up_to_the_event_limit(tmp_path):
    huge = tmp_path / "1000.json"
    with open(huge, "wb") as f:
        f.write(b"{")
        f.truncate(64 * 1024 * 1024)  # a stranger's 64 MiB file (sparse: no disk taken)
    env, raw = read_sidecar(huge)
    assert env == {} and len(raw) == MAX_PAYLOAD_BYTES + 1  # counted as taken, never read whole
    # store_frame then takes the next name, as for any other capture's sidecar
    (tmp_path / "cam0").mkdir()
    huge.rename(tmp_path / "cam0" / "1000.json")
    src = sha256(b"pixels")
    st = store_frame(tmp_path, "cam0", 1000, "cap1", src, b"JXL", None, builder("cap1", src))
    assert st.slot.suffix == 1 and (tmp_path / "cam0" / "1000.json").stat().st_size == 64 * 1024 * 1024


def test_a_sidecar_at_the_limit_is_still_read(tmp_path):
    p = tmp_path / "1.json"
    doc = {"data": {"pad": ""}}
    doc["data"]["pad"] = "x" * (MAX_PAYLOAD_BYTES - len(json.dumps(doc)))
    p.write_text(json.dumps(doc))
    assert p.stat().st_size == MAX_PAYLOAD_BYTES
    env, raw = read_sidecar(p)
    assert env == doc and len(raw) == MAX_PAYLOAD_BYTES
