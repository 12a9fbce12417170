"""Child processes of the site: started with a log file, stopped gently then for sure, or killed."""

from __future__ import annotations

import os
import pwd
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path


class StartError(RuntimeError):
    """A server did not come up; the message says which and where its log is."""


def run_as() -> str | None:
    """PostgreSQL refuses to run as root: as root, its processes run as the `postgres` user."""
    if os.geteuid() != 0:
        return None
    try:
        pwd.getpwnam("postgres")
    except KeyError:
        raise StartError("running as root needs the postgres user (apt-get install postgresql-15)") from None
    return "postgres"


def chown_tree(path: Path, user: str) -> None:
    entry = pwd.getpwnam(user)
    for root, dirs, files in os.walk(path):
        os.chown(root, entry.pw_uid, entry.pw_gid)
        for name in dirs + files:
            os.chown(os.path.join(root, name), entry.pw_uid, entry.pw_gid, follow_symlinks=False)


def listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.3):
            return True
    except OSError:
        return False


def wait_for(check: Callable[[], bool], timeout: float, what: str, proc: Proc | None = None) -> None:
    """Until check() holds; StartError naming `what` (and the process's log) after timeout, or at once
    when the process died."""
    deadline = time.monotonic() + timeout
    while not check():
        if proc is not None and not proc.running:
            raise StartError(
                f"{what}: {proc.name} exited with {proc.popen.returncode if proc.popen else '?'}; see {proc.log_path}"
            )
        if time.monotonic() > deadline:
            raise StartError(f"{what}: not ready after {timeout:.0f} s; see {proc.log_path if proc else 'its log'}")
        time.sleep(0.1)


@dataclass
class Proc:
    name: str
    argv: Sequence[str]
    log_path: Path
    cwd: Path | None = None
    user: str | None = None
    env: dict[str, str] | None = None
    popen: subprocess.Popen[bytes] | None = field(default=None, repr=False)

    @property
    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen is not None else None

    def start(self) -> Proc:
        if self.running:
            return self
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "ab") as log:
            self.popen = subprocess.Popen(
                list(self.argv),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                cwd=self.cwd,
                user=self.user,
                env=self.env,
                start_new_session=True,  # a Ctrl-C in the terminal reaches us, and we stop it in order
            )
        return self

    def send(self, sig: int) -> None:
        """A signal to the process, if it still runs."""
        if self.running:
            assert self.popen is not None
            self.popen.send_signal(sig)

    def stop(self, timeout: float = 10.0, sig: int = signal.SIGTERM) -> None:
        """sig (SIGTERM), then SIGKILL after timeout."""
        p = self.popen
        if p is None or p.poll() is not None:
            return
        p.send_signal(sig)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()

    def kill(self) -> None:
        """SIGKILL and reap: the crash a fault scenario wants."""
        p = self.popen
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()
