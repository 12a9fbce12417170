"""`fgc recorder verify`: every catalogued image still on disk and byte-identical to its CamEvent's sha256.

Reads the catalog (`files`, read-only) and the files under the output directory; writes nothing. A file
retention deleted is recorded as deleted and not missing; a CamEvent without a sha256 (stored by an
older encoder) can only be checked for presence.
"""

from __future__ import annotations

import hashlib
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Finding:
    path: str  # <label>/<name>.jxl
    problem: str  # "ok" | "missing" | "altered" | "unchecked" (no sha256 in the CamEvent)
    detail: str = ""


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def verify(conn: sqlite3.Connection, output_dir: str | Path) -> Iterator[Finding]:
    root = Path(output_dir)
    rows = conn.execute(
        "SELECT path, sha256, bytes FROM files WHERE state IN ('present', 'undeletable') ORDER BY unix_ms, path"
    ).fetchall()
    for rel, digest, size in rows:
        path = root / rel
        if not path.is_file():
            yield Finding(rel, "missing", f"{path} does not exist")
            continue
        if digest is None:
            yield Finding(rel, "unchecked", "the CamEvent carries no sha256")
            continue
        got = file_sha256(path)
        if got != digest:
            yield Finding(
                rel, "altered", f"sha256 {got}, the CamEvent says {digest} ({path.stat().st_size} of {size} bytes)"
            )
        else:
            yield Finding(rel, "ok")
