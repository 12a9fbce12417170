"""Measures free space on the output disk and what the frame spool holds (the shell samples it)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any


def disk_report(output_dir: Path, spool_dir: Path) -> dict[str, Any]:
    out: dict[str, Any] = {"output_dir": str(output_dir), "spool_dir": str(spool_dir)}
    try:
        u = shutil.disk_usage(output_dir if output_dir.exists() else output_dir.parent)
        out.update(total_bytes=u.total, free_bytes=u.free, used_fraction=round(1 - u.free / u.total, 4))
    except OSError as exc:
        out["error"] = f"output disk: {exc.strerror or exc}"
    files = size = 0
    try:
        with os.scandir(spool_dir) as it:
            for e in it:
                if e.is_file(follow_symlinks=False):
                    files += 1
                    size += e.stat(follow_symlinks=False).st_size
        su = shutil.disk_usage(spool_dir)
        out.update(spool_files=files, spool_bytes=size, spool_free_bytes=su.free, spool_total_bytes=su.total)
    except OSError:
        out.update(spool_files=0, spool_bytes=0)  # no spool yet (the camera-service creates it)
    return out
