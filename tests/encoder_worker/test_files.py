"""Disk side: atomic durable writes, output names, spool listing, claims and the rejected/ folder."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from encoder_worker.files import Claim, list_spool, remove_stale_temps


def test_list_spool_oldest_first_and_skips_others(tmp_path):
    for i, name in enumerate(["b.cam0.frame", "a.cam1.frame", ".c.cam0.frame.tmp", "notes.txt"]):
        (tmp_path / name).write_bytes(b"x")
        os.utime(tmp_path / name, (1000 + (10 - i), 1000 + (10 - i)))
    (tmp_path / "rejected").mkdir()
    (tmp_path / "rejected" / "z.cam0.frame").write_bytes(b"x")
    assert [e.path.name for e in list_spool(tmp_path)] == ["a.cam1.frame", "b.cam0.frame"]
    assert list_spool(tmp_path / "missing") == []


def test_claim_is_exclusive_across_processes_and_freed_by_death(tmp_path):
    f = tmp_path / "a.cam0.frame"
    f.write_bytes(b"data")
    # the with block closes the holder's stdout pipe and waits for it
    with subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl,os,sys,time; fd=os.open(sys.argv[1],os.O_RDONLY); "
            "fcntl.flock(fd,fcntl.LOCK_EX); print('locked',flush=True); time.sleep(60)",
            str(f),
        ],
        stdout=subprocess.PIPE,
        text=True,
    ) as holder:
        try:
            assert holder.stdout.readline().strip() == "locked"
            assert Claim.take(f) is None
        finally:
            holder.kill()
    claim = Claim.take(f)
    assert claim is not None
    with claim.mapped() as data:
        assert data == b"data"
    assert Claim.take(f) is None  # a second claim in this process too (flock is per open file)
    claim.delete()
    claim.release()
    assert not f.exists() and Claim.take(f) is None


def test_claim_after_delete_by_a_sibling_is_refused(tmp_path):
    f = tmp_path / "a.cam0.frame"
    f.write_bytes(b"data")
    first = Claim.take(f)
    fd = os.open(f, os.O_RDONLY)  # a sibling opened it before the delete
    first.delete()
    first.release()
    assert os.fstat(fd).st_nlink == 0
    os.close(fd)
    assert Claim.take(f) is None


def test_the_mapping_gives_the_bytes_without_a_copy_and_is_closed_on_leaving(tmp_path):
    f = tmp_path / "a.cam0.frame"
    f.write_bytes(bytes(range(256)) * 40)
    claim = Claim.take(f)
    try:
        with claim.mapped() as data:
            assert data.readonly and bytes(data) == f.read_bytes()
            arr = np.frombuffer(data[16:], dtype=np.uint8)
            assert arr[0] == 16 and not arr.flags.writeable
            del arr
        with pytest.raises(ValueError):
            data[0]  # released: the mapping is gone
    finally:
        claim.release()


def test_an_empty_file_maps_to_no_bytes(tmp_path):
    f = tmp_path / "a.cam0.frame"
    f.write_bytes(b"")
    claim = Claim.take(f)
    try:
        with claim.mapped() as data:
            assert len(data) == 0
    finally:
        claim.release()


def test_a_view_outliving_the_mapping_is_an_error_not_a_silent_leak(tmp_path):
    f = tmp_path / "a.cam0.frame"
    f.write_bytes(b"0123456789")
    claim = Claim.take(f)
    try:
        kept = []
        with pytest.raises(BufferError), claim.mapped() as data:
            kept.append(np.frombuffer(data[2:], dtype=np.uint8))
        assert bytes(kept[0]) == b"23456789"
    finally:
        claim.release()


def test_reject_moves_aside_without_overwriting(tmp_path):
    for n in range(2):
        f = tmp_path / "a.cam0.frame"
        f.write_bytes(b"bad %d" % n)
        c = Claim.take(f)
        target = c.reject()
        c.release()
        assert not f.exists()
        assert target.exists()
    names = sorted(p.name for p in (tmp_path / "rejected").iterdir())
    assert names == ["a.cam0.frame", "a.cam0.frame.1"]
    assert (tmp_path / "rejected" / "a.cam0.frame").read_bytes() == b"bad 0"


def test_stale_temp_files_are_removed_fresh_ones_and_others_kept(tmp_path):
    cam = tmp_path / "cam0"
    cam.mkdir()
    names = {
        ".1797.jxl.4242.tmp": 1000.0,
        ".1797.thumb.jpg.4242.tmp": 1000.0,  # a dead worker's
        ".1798.jxl.77.tmp": 1990.0,  # a sibling mid-write
        "1797.jxl": 1000.0,
        ".hidden": 1000.0,
    }
    for name, mtime in names.items():
        (cam / name).write_bytes(b"x")
        os.utime(cam / name, (mtime, mtime))
    assert remove_stale_temps(tmp_path, 300.0, now=2000.0) == 2
    assert sorted(p.name for p in cam.iterdir()) == [".1798.jxl.77.tmp", ".hidden", "1797.jxl"]
    assert remove_stale_temps(tmp_path / "missing", 300.0) == 0


def test_rejected_is_kept_within_its_bounds_oldest_first(tmp_path):
    from encoder_worker.files import prune_rejected

    rej = tmp_path / "rejected"
    rej.mkdir()
    for i in range(5):
        (rej / f"c{i}.cam0.frame").write_bytes(b"x" * 100)
        os.utime(rej / f"c{i}.cam0.frame", ns=(10**18 + i, 10**18 + i))
    assert prune_rejected(tmp_path, 10, 10_000) == []
    assert prune_rejected(tmp_path, 3, 10_000) == [("c0.cam0.frame", 100), ("c1.cam0.frame", 100)]
    assert prune_rejected(tmp_path, 10, 150) == [("c2.cam0.frame", 100), ("c3.cam0.frame", 100)]
    assert sorted(p.name for p in rej.iterdir()) == ["c4.cam0.frame"]
    assert prune_rejected(tmp_path / "none", 1, 1) == []
