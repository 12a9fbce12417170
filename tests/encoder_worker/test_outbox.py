"""The outbox on a real filesystem: .jxl + thumbnail + sidecar written once, never overwritten; the same
frame found again; another capture on the same name takes the next suffix."""

from __future__ import annotations

import json

import pytest

from encoder_worker.outbox import NameTaken, find_stored, nothing_stored_at, sha256, slot, store_frame, write_new


def builder(capture_id: str, source: str):
    def build(s, jxl_sha):
        data = {"capture_id": capture_id, "label": "cam0", "source_sha256": source, "sha256": jxl_sha}
        if s.suffix:
            data["name_suffix"] = s.suffix
        return {"id": f"ev-{capture_id}-{s.suffix}", "data": data}

    return build


def test_write_new_never_replaces_other_bytes(tmp_path):
    p = tmp_path / "a.jxl"
    assert write_new(p, b"one") is True
    assert write_new(p, b"one") is False  # the same bytes: nothing to do
    with pytest.raises(FileExistsError):
        write_new(p, b"two")
    assert p.read_bytes() == b"one"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.jxl"]  # no temp left behind


def test_write_new_failure_leaves_neither_the_file_nor_a_temp(tmp_path):
    with pytest.raises((OSError, TypeError)):
        write_new(tmp_path / "a.jxl", object())  # not bytes: the write raises mid-way
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "blocker").write_text("a file, not a directory")
    with pytest.raises(OSError):
        write_new(tmp_path / "blocker" / "1.jxl", b"x")


def test_a_frame_is_stored_with_its_sidecar_and_found_again(tmp_path):
    src = sha256(b"pixels")
    st = store_frame(tmp_path, "cam0", 1000, "cap1", src, b"JXL", b"JPG", builder("cap1", src))
    assert not st.reused and st.slot.suffix == 0
    assert (tmp_path / "cam0" / "1000.jxl").read_bytes() == b"JXL"
    assert (tmp_path / "cam0" / "1000.thumb.jpg").read_bytes() == b"JPG"
    side = json.loads((tmp_path / "cam0" / "1000.json").read_bytes())
    assert side == st.envelope and side["data"]["sha256"] == sha256(b"JXL")
    assert (tmp_path / "cam0" / "1000.json").read_bytes() == st.payload  # the exact bytes announced
    again = find_stored(tmp_path, "cam0", 1000, "cap1", src)
    assert again is not None and again.reused and again.envelope["id"] == st.envelope["id"]
    # storing it once more (a crash after the sidecar, before the spool delete) writes nothing new
    st2 = store_frame(tmp_path, "cam0", 1000, "cap1", src, b"JXL", b"JPG", builder("cap1", src))
    assert st2.reused and st2.envelope["id"] == st.envelope["id"]
    assert sorted(p.name for p in (tmp_path / "cam0").iterdir()) == [
        "1000.jpg".replace(".jpg", ".json"),
        "1000.jxl",
        "1000.thumb.jpg",
    ]


@pytest.mark.parametrize("why", ["another capture id", "the same capture id, other pixels"])
def test_a_second_capture_on_the_same_name_gets_a_suffix_and_nothing_is_overwritten(tmp_path, why):
    first_src, second_src = sha256(b"a"), sha256(b"b")
    store_frame(tmp_path, "cam0", 1000, "cap1", first_src, b"FIRST", b"T1", builder("cap1", first_src))
    cid = "cap2" if why == "another capture id" else "cap1"
    st = store_frame(tmp_path, "cam0", 1000, cid, second_src, b"SECOND", b"T2", builder(cid, second_src))
    assert st.slot.suffix == 1 and st.envelope["data"]["name_suffix"] == 1
    assert (tmp_path / "cam0" / "1000.jxl").read_bytes() == b"FIRST"
    assert (tmp_path / "cam0" / "1000-1.jxl").read_bytes() == b"SECOND"
    assert (tmp_path / "cam0" / "1000-1.thumb.jpg").read_bytes() == b"T2"
    assert json.loads((tmp_path / "cam0" / "1000-1.json").read_bytes())["data"]["capture_id"] == cid


def test_a_crash_between_the_jxl_and_the_sidecar_is_completed_in_place(tmp_path):
    src = sha256(b"p")
    s = slot(tmp_path, "cam0", 7, 0)
    s.jxl.parent.mkdir()
    s.jxl.write_bytes(b"JXL")  # the .jxl made it, the sidecar did not
    st = store_frame(tmp_path, "cam0", 7, "c", src, b"JXL", None, builder("c", src))
    assert st.slot.suffix == 0 and s.sidecar.exists() and not st.reused
    # a stranger's .jxl without a sidecar is not ours: the frame goes to the next name
    t = slot(tmp_path, "cam0", 8, 0)
    t.jxl.write_bytes(b"SOMEONE ELSE")
    st = store_frame(tmp_path, "cam0", 8, "d", src, b"JXL", None, builder("d", src))
    assert st.slot.suffix == 1 and t.jxl.read_bytes() == b"SOMEONE ELSE"


def test_names_run_out_only_after_many_captures(tmp_path, monkeypatch):
    import encoder_worker.outbox as outbox

    monkeypatch.setattr(outbox, "MAX_SUFFIX", 3)
    for i in range(3):
        store_frame(tmp_path, "cam0", 1, f"c{i}", sha256(b"%d" % i), b"%d" % i, None, builder(f"c{i}", "x"))
    with pytest.raises(NameTaken):
        store_frame(tmp_path, "cam0", 1, "c9", sha256(b"9"), b"9", None, builder("c9", "y"))


def test_nothing_stored_at_a_name_until_a_file_holds_it(tmp_path):
    assert nothing_stored_at(tmp_path, "cam0", 1000)
    (tmp_path / "cam0").mkdir()
    (tmp_path / "cam0" / "1000.jxl").write_bytes(b"x")  # a crash between the .jxl and its sidecar
    assert not nothing_stored_at(tmp_path, "cam0", 1000)
    (tmp_path / "cam0" / "1001.json").write_bytes(b"{}")
    assert not nothing_stored_at(tmp_path, "cam0", 1001)
    assert nothing_stored_at(tmp_path, "cam0", 1002)
