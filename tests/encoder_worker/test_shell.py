"""The shell's own checks without a broker: which spool paths a frame event may name, config errors at start."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from encoder_worker.service import BadFrameEvent, spool_file_for
from tests.fixtures.broker import REPO


def _event(path, capture_id="c1", label="cam0"):
    return {"capture_id": capture_id, "label": label, "spool_path": str(path)}


def test_spool_paths_inside_the_spool_dir_with_the_right_name_only(tmp_path):
    spool_dir = tmp_path / "spool"
    spool_dir.mkdir()
    (tmp_path / "outside").mkdir()
    assert spool_file_for(_event(spool_dir / "c1.cam0.frame"), spool_dir) == spool_dir.resolve() / "c1.cam0.frame"
    os.symlink(tmp_path / "outside", spool_dir / "link")
    bad = [
        spool_dir / "c2.cam0.frame",  # another capture's file
        spool_dir / "c1.cam1.frame",  # another camera's file
        spool_dir / "rejected" / "c1.cam0.frame",  # a file set aside
        spool_dir / ".." / "outside" / "c1.cam0.frame",  # climbs out
        spool_dir / "link" / "c1.cam0.frame",  # a symlink out
        tmp_path / "c1.cam0.frame",
        "/etc/passwd",
        "c1.cam0.frame",
    ]
    for path in bad:
        with pytest.raises(BadFrameEvent) as exc:
            spool_file_for(_event(path), spool_dir)
        assert exc.value.code == "encoder.bad_spool_path", path


def test_relative_spool_paths_resolve_against_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "run" / "spool").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert (
        spool_file_for(_event("run/spool/c1.cam0.frame"), tmp_path / "run" / "spool").parent
        == (tmp_path / "run" / "spool").resolve()
    )


@pytest.mark.parametrize(
    "env,needle",
    [
        ({"FGC_ENCODER_WORKER__EFFORT": "0"}, "[encoder_worker] effort"),
        ({"FGC_ENCODER_WORKER__THREADS": "many"}, "[encoder_worker] threads"),
        ({"FGC_ENCODER_WORKER__INSTANCE": "a/b"}, "instance 'a/b'"),
    ],
)
def test_a_bad_config_value_stops_the_process_naming_the_key(env, needle):
    r = subprocess.run(
        [sys.executable, "-m", "encoder_worker", "--config", str(REPO / "config" / "sim.toml")],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=30,
        cwd=REPO,
    )
    assert r.returncode == 2
    assert needle in r.stderr, r.stderr


def test_a_symlinked_spool_dir_names_each_file_one_way(tmp_path):
    real = tmp_path / "tmpfs-spool"
    real.mkdir()
    os.symlink(real, tmp_path / "spool")
    via_link = spool_file_for(_event(tmp_path / "spool" / "c1.cam0.frame"), tmp_path / "spool")
    via_real = spool_file_for(_event(real / "c1.cam0.frame"), tmp_path / "spool")
    assert via_link == via_real == real.resolve() / "c1.cam0.frame"
