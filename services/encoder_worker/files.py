"""Disk side of the worker: durable atomic writes, output naming, and the spool directory (list, claim, reject)."""

from __future__ import annotations

import errno
import fcntl
import logging
import mmap
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

from .spool import REJECTED_DIR, parse_name

log = logging.getLogger("fgc.encoder_worker.files")


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Make a rename durable; some filesystems (tmpfs) refuse fsync on a directory, which is harmless."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP):
            raise
    finally:
        os.close(fd)


def make_dirs_durable(path: str | os.PathLike[str]) -> None:
    """mkdir -p, and fsync the parent of each directory it made: a new `<output_dir>/<label>/`'s own entry
    must survive a power cut, or the files fsynced inside it are lost with it (fsync of a file or of
    its directory does not make that directory's name durable). A directory that exists costs a stat."""
    path = Path(path)
    made = []
    p = path
    while not p.is_dir():
        made.append(p)
        if p.parent == p:
            break
        p = p.parent
    if not made:
        return
    path.mkdir(parents=True, exist_ok=True)  # a sibling worker may make it at the same moment: fine
    for d in reversed(made):
        fsync_dir(d.parent)


def read_at_most(path: str | os.PathLike[str], limit: int) -> bytes:
    """The file's first limit + 1 bytes at most (one byte more than allowed tells an oversized file), so
    a stranger's huge file under an expected name cannot make a worker read all of it into memory."""
    with open(path, "rb") as f:
        return f.read(limit + 1)


_TEMP_RE = re.compile(r"^\..+\.\d+\.tmp$")


def remove_stale_temps(output_dir: str | os.PathLike[str], older_than_s: float, now: float | None = None) -> int:
    """Delete temp files a killed worker left in <output_dir>/<label>/ (only old ones: a sibling may be
    writing a fresh one right now). Returns how many were removed; errors are logged, never raised."""
    now = time.time() if now is None else now
    removed = 0
    try:
        labels = [e for e in os.scandir(output_dir) if e.is_dir(follow_symlinks=False)]
    except OSError:
        return 0
    for label in labels:
        try:
            entries = list(os.scandir(label.path))
        except OSError:
            continue
        for e in entries:
            try:
                if (
                    _TEMP_RE.match(e.name)
                    and e.is_file(follow_symlinks=False)
                    and now - e.stat(follow_symlinks=False).st_mtime > older_than_s
                ):
                    os.unlink(e.path)
                    removed += 1
            except OSError as exc:
                log.warning("could not remove stale temp file %s: %s", e.path, exc)
    if removed:
        log.info("removed %d stale temp file(s) under %s", removed, output_dir)
    return removed


@dataclass(frozen=True)
class SpoolEntry:
    path: Path
    capture_id: str
    label: str
    mtime: float


def list_spool(spool_dir: str | os.PathLike[str]) -> list[SpoolEntry]:
    """Final spool files, oldest first (temp files, the rejected/ folder and strangers are skipped)."""
    out: list[SpoolEntry] = []
    try:
        it = os.scandir(spool_dir)
    except FileNotFoundError:
        return out
    with it:
        for e in it:
            ids = parse_name(e.name)
            if ids is None or not e.is_file(follow_symlinks=False):
                continue
            try:
                mtime = e.stat(follow_symlinks=False).st_mtime
            except FileNotFoundError:  # a sibling just finished it
                continue
            out.append(SpoolEntry(Path(e.path), ids[0], ids[1], mtime))
    out.sort(key=lambda s: (s.mtime, s.path.name))
    return out


class Claim:
    """An exclusive advisory lock on one spool file, so sibling workers never encode it at the same time.

    flock is released by the kernel when the process dies, so a SIGKILLed worker's frame is free again.
    """

    def __init__(self, path: Path, fd: int):
        self.path = path
        self.fd = fd

    @classmethod
    def take(cls, path: Path) -> Claim | None:
        """The claim, or None when the file is gone or a sibling holds it."""
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        except (FileNotFoundError, NotADirectoryError):
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        # a sibling may have deleted the file between our open and our lock: then it is done
        if os.fstat(fd).st_nlink == 0:
            os.close(fd)
            return None
        return cls(path, fd)

    def mapped(self) -> Mapped:
        """The file's bytes, mapped read-only instead of copied (`with claim.mapped() as data:`).

        Close it (leave the `with`) before the file is deleted or moved, and let no view of it outlive
        that: a numpy array or memoryview still holding the mapping makes the close fail loudly.
        Spool files are renamed into place whole and never rewritten, so nothing shrinks them under
        the mapping (a file cut shorter while mapped would fault on access: the process would die and
        the file be read afresh, and rejected, on restart).
        """
        return Mapped(self.fd)

    def delete(self) -> None:
        """Remove the spool file (only after its .jxl is durable and the stored event acknowledged)."""
        os.unlink(self.path)
        fsync_dir(self.path.parent)

    def reject(self) -> Path:
        """Move a corrupt file aside to <spool_dir>/rejected/ (never deleted) and return its new path."""
        target_dir = self.path.parent / REJECTED_DIR
        target_dir.mkdir(exist_ok=True)
        target = target_dir / self.path.name
        n = 1
        while target.exists():
            target = target_dir / f"{self.path.name}.{n}"
            n += 1
        os.rename(self.path, target)
        fsync_dir(self.path.parent)
        return target

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)  # closing drops the flock
            self.fd = -1


class Mapped:
    """A read-only mapping of an open file as a memoryview; an empty file gives an empty view (mmap refuses it)."""

    def __init__(self, fd: int):
        size = os.fstat(fd).st_size
        self._mm = mmap.mmap(fd, size, prot=mmap.PROT_READ) if size > 0 else None
        self.view = memoryview(self._mm if self._mm is not None else b"")

    def __enter__(self) -> memoryview:
        return self.view

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        try:
            self.close()
        except BufferError:
            if exc_type is None:
                raise  # a view of the pixels outlived the encode: a bug to see, not to hide
            # an exception's traceback still holds a view: the mapping goes when the traceback does

    def close(self) -> None:
        self.view.release()
        if self._mm is not None:
            self._mm.close()


def prune_rejected(spool_dir: str | os.PathLike, max_files: int, max_bytes: int) -> list[tuple[str, int]]:
    """Keep <spool_dir>/rejected/ within max_files and max_bytes (the spool is often a tmpfs, i.e.
    memory): delete the oldest files until it fits. Returns (name, bytes) of each one deleted."""
    target = Path(spool_dir) / REJECTED_DIR
    try:
        entries = [e for e in os.scandir(target) if e.is_file(follow_symlinks=False)]
    except FileNotFoundError:
        return []
    files = []
    for e in entries:
        try:
            st = e.stat(follow_symlinks=False)
        except FileNotFoundError:
            continue
        files.append((st.st_mtime_ns, e.name, st.st_size))
    files.sort()
    total = sum(f[2] for f in files)
    dropped: list[tuple[str, int]] = []
    while files and (len(files) > max_files or total > max_bytes):
        _, name, size = files.pop(0)
        try:
            os.unlink(target / name)
        except FileNotFoundError:
            pass
        total -= size
        dropped.append((name, size))
    return dropped
