"""The transactional outbox of a stored frame: .jxl, thumbnail and the CamEvent sidecar, never overwritten.

A capture is durable when its files are. For one frame the worker writes, in one directory,
`<unix_ms>.jxl`, `<unix_ms>.thumb.jpg` and last `<unix_ms>.json` — the exact envelope it then
publishes (same id) — each to a temp name, fsynced and linked into place without replacing anything,
then fsyncs the directory once. Only after that is the CamEvent announced, so a broker that drops the
announcement loses nothing: the recorder reconciles its catalog from the sidecars.

Never overwritten: a name held by another capture (the clock stepped back, a replayed trigger, a reused
capture id with other pixels) makes the later frame take the next free name, `<unix_ms>-<n>.*`,
and its CamEvent says so (`name_suffix`). The same frame stored again (a crash before the spool file
was deleted, a lost PUBACK) finds its own sidecar — same capture id, label and pixel hash — and
reuses it instead of writing anything.
"""

from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fgc_common.schemas import MAX_PAYLOAD_BYTES

from .files import fsync_dir, make_dirs_durable, read_at_most

log = logging.getLogger("fgc.encoder_worker.outbox")

MAX_SUFFIX = 1000  # names tried for one <unix_ms> before giving up (a bug or a hostile flood, not a clock)


@dataclass(frozen=True)
class Slot:
    jxl: Path
    thumb: Path
    sidecar: Path
    suffix: int  # 0: the plain <unix_ms> name


def slot(output_dir: Path, label: str, unix_ms: int, suffix: int) -> Slot:
    stem = f"{unix_ms}" if suffix == 0 else f"{unix_ms}-{suffix}"
    base = Path(output_dir).absolute() / label
    return Slot(base / f"{stem}.jxl", base / f"{stem}.thumb.jpg", base / f"{stem}.json", suffix)


def sha256(data: bytes | memoryview) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class Stored:
    """What ended up on disk for one frame, and the envelope to announce (bytes exactly as in the sidecar)."""

    envelope: dict[str, Any]
    payload: bytes
    slot: Slot
    reused: bool  # found already stored (same frame): nothing was written now


class NameTaken(Exception):
    """Every candidate name for this <label>/<unix_ms> is held by another capture."""


def _same_bytes(path: Path, data: bytes) -> bool:
    try:
        if path.stat().st_size != len(data):
            return False
        return path.read_bytes() == data
    except FileNotFoundError:
        return False


def write_new(path: Path, data: bytes) -> bool:
    """Write path without ever replacing it: temp + fsync + link. True if written, False if the same
    bytes were there already; FileExistsError if other bytes are. The caller fsyncs the directory."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.link(tmp, path)  # atomic and fails if the name exists: a rename that cannot overwrite
        except FileExistsError:
            if _same_bytes(path, data):
                return False
            raise
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP):
                raise
            # a filesystem without hard links: check, then rename (a sibling could race in between)
            if path.exists():
                if _same_bytes(path, data):
                    return False
                raise FileExistsError(errno.EEXIST, "exists", str(path)) from None
            os.rename(tmp, path)
            return True
        return True
    finally:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass


def read_sidecar(path: Path) -> tuple[dict[str, Any], bytes] | None:
    """(envelope, bytes) of a sidecar, None when there is none; an unreadable one counts as taken."""
    try:
        raw = read_at_most(path, MAX_PAYLOAD_BYTES)  # a sidecar is an event: never more than the limit
    except FileNotFoundError:
        return None
    try:
        env = json.loads(raw) if len(raw) <= MAX_PAYLOAD_BYTES else {}
    except ValueError:
        env = {}
    return (env if isinstance(env, dict) else {}), raw


def same_frame(env: dict[str, Any], capture_id: str, label: str, source_sha256: str) -> bool:
    data = env.get("data")
    return (
        isinstance(data, dict)
        and data.get("capture_id") == capture_id
        and data.get("label") == label
        and data.get("source_sha256") == source_sha256
    )


def store_frame(
    output_dir: Path,
    label: str,
    unix_ms: int,
    capture_id: str,
    source_sha256: str,
    jxl: bytes,
    thumbnail: bytes | None,
    build: Callable[[Slot, str], dict[str, Any]],
) -> Stored:
    """Store one encoded frame; `build(slot, jxl_sha256)` returns the envelope to write and announce."""
    make_dirs_durable(Path(output_dir) / label)
    jxl_sha = sha256(jxl)
    for n in range(MAX_SUFFIX):
        s = slot(output_dir, label, unix_ms, n)
        found = read_sidecar(s.sidecar)
        if found is not None:
            env, raw = found
            if not same_frame(env, capture_id, label, source_sha256):
                continue  # another capture's name
            if not s.jxl.exists():  # only the sidecar survived (a file deleted by hand): restore it
                try:
                    write_new(s.jxl, jxl)
                except FileExistsError:
                    pass  # raced with a sibling: its bytes are there now
                fsync_dir(s.jxl.parent)
            return Stored(env, raw, s, reused=True)
        # no sidecar: a crash between the .jxl and the sidecar left ours, or the name is someone else's
        if s.jxl.exists() and not _same_bytes(s.jxl, jxl):
            continue
        if thumbnail is not None and s.thumb.exists() and not _same_bytes(s.thumb, thumbnail):
            continue
        env = build(s, jxl_sha)
        payload = json.dumps(env, separators=(",", ":")).encode()
        try:
            write_new(s.jxl, jxl)
            if thumbnail is not None:
                write_new(s.thumb, thumbnail)
            write_new(s.sidecar, payload)  # last: its presence marks the frame stored
        except FileExistsError:
            continue  # a sibling took this name between our checks and our writes
        fsync_dir(s.jxl.parent)  # once per frame: the three links are durable together
        return Stored(env, payload, s, reused=False)
    raise NameTaken(f"{label}/{unix_ms}: {MAX_SUFFIX} names taken by other captures")


def nothing_stored_at(output_dir: Path, label: str, unix_ms: int) -> bool:
    """True when no file holds <label>/<unix_ms> yet: then find_stored would find nothing, whatever the
    pixel hash (names are taken in order), so the hash need not come first. Raises OSError like it."""
    s = slot(output_dir, label, unix_ms, 0)
    return not s.sidecar.exists() and not s.jxl.exists()


def find_stored(output_dir: Path, label: str, unix_ms: int, capture_id: str, source_sha256: str) -> Stored | None:
    """The frame's own sidecar if it was stored before (checked before encoding it again)."""
    for n in range(MAX_SUFFIX):
        s = slot(output_dir, label, unix_ms, n)
        found = read_sidecar(s.sidecar)
        if found is None:
            if not s.jxl.exists():
                return None  # names are taken in order: past the first free one there is nothing
            continue
        env, raw = found
        if same_frame(env, capture_id, label, source_sha256) and s.jxl.exists():
            return Stored(env, raw, s, reused=True)
    return None
