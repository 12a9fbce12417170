"""A real systemd as PID 1, for the unit tests that need one: systemd-nspawn boots this machine's own
root file system through a throw-away overlay (tmpfs upper layer), in a network namespace of its own
(its own loopback: the broker's port and the fake cameras' addresses collide with nobody's).

The rig is installed into it the way a rig computer is: `deploy/systemd/install.sh install` (SIM=1)
runs in a chroot of the overlay before the boot, on the host's network (pip reaches the package index),
exactly the "systemd is not running here" path of the installer; then systemd boots and starts
fgc-sim.target by itself. Commands run inside with nsenter into the container's namespaces.

Needs root, systemd-nspawn (Debian's systemd-container) and overlayfs; `unavailable()` says what is missing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid
from pathlib import Path

from tests.harness.wait import wait_until


def unavailable() -> str | None:
    if os.geteuid() != 0:
        return "booting systemd in a container needs root"
    if shutil.which("systemd-nspawn") is None:
        return "systemd-nspawn missing (apt-get install systemd-container)"
    if "overlay" not in Path("/proc/filesystems").read_text():
        return "no overlayfs in this kernel"
    return None


def _run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, **kw)


class SystemdBox:
    def __init__(self, workdir: Path):
        self.workdir = workdir
        self.mnt = workdir / "mnt"
        self.root = self.mnt / "root"
        self.machine = f"fgc-test-{uuid.uuid4().hex[:8]}"
        self.proc: subprocess.Popen | None = None
        self.leader: int | None = None
        self.log_path = workdir / "nspawn.log"
        self._mounts: list[Path] = []

    # ---- the file system ----------------------------------------------------------------------------
    def mount(self) -> SystemdBox:
        self.mnt.mkdir(parents=True)
        self._mount(["-t", "tmpfs", "-o", "size=8g", "tmpfs", str(self.mnt)], self.mnt)
        for d in ("upper", "work", "root"):
            (self.mnt / d).mkdir()
        # upper on another file system than the lower (/): overlayfs refuses overlapping layers
        opts = f"lowerdir=/,upperdir={self.mnt / 'upper'},workdir={self.mnt / 'work'}"
        self._mount(["-t", "overlay", "overlay", "-o", opts, str(self.root)], self.root)
        (self.root / "etc" / "machine-id").write_text(uuid.uuid4().hex + "\n")  # not the host's
        return self

    def _mount(self, args: list[str], target: Path) -> None:
        subprocess.run(["mount", *args], check=True)
        self._mounts.append(target)

    def path(self, inside: str) -> Path:
        """A path of the container, seen from the host (before and while it runs)."""
        return self.root / inside.lstrip("/")

    def chroot(self, script: str, cwd: str, env: dict[str, str], timeout: float) -> subprocess.CompletedProcess:
        """A shell script in a chroot of the (not yet booted) container, on the host's network."""
        binds = [Path(p) for p in ("/proc", "/sys", "/dev")]
        for b in binds:
            subprocess.run(["mount", "--rbind", str(b), str(self.path(str(b)))], check=True)
        try:
            return _run(
                ["chroot", str(self.root), "/bin/bash", "-c", f"cd {cwd} && {script}"],
                env={"PATH": "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin", **env},
                timeout=timeout,
            )
        finally:
            for b in reversed(binds):
                subprocess.run(["umount", "-R", str(self.path(str(b)))], check=False)

    # ---- the boot -----------------------------------------------------------------------------------
    def boot(self, timeout: float = 120) -> SystemdBox:
        argv = [
            "systemd-nspawn",
            f"--directory={self.root}",
            f"--machine={self.machine}",
            "--boot",
            "--private-network",
            "--register=no",  # no machined on the host: no bus to register with
            "--keep-unit",
            "--link-journal=no",
            "--quiet",
        ]
        self.log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.leader = wait_until(self._find_leader, timeout, "systemd as PID 1 of the container", interval=0.2)
        state = ""

        def settled() -> bool:
            nonlocal state
            state = self.run(["systemctl", "is-system-running"]).stdout.strip()
            return state in ("running", "degraded")

        wait_until(settled, timeout, "the container's systemd to finish booting", interval=0.5)
        return self

    def _find_leader(self) -> int | None:
        """The host pid of the container's PID 1 (a descendant of nspawn whose pid inside is 1)."""
        if self.proc is None or self.proc.poll() is not None:
            raise AssertionError(f"systemd-nspawn exited:\n{self.log_path.read_text(errors='replace')[-3000:]}")
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                status = (entry / "status").read_text()
            except OSError:
                continue
            nspid = next((ln.split()[1:] for ln in status.splitlines() if ln.startswith("NSpid:")), [])
            if len(nspid) == 2 and nspid[1] == "1" and self._descends_from(int(entry.name), self.proc.pid):
                return int(entry.name)
        return None

    @staticmethod
    def _descends_from(pid: int, ancestor: int) -> bool:
        while pid > 1:
            if pid == ancestor:
                return True
            try:
                stat = Path(f"/proc/{pid}/stat").read_text()
            except OSError:
                return False
            pid = int(stat.rpartition(")")[2].split()[1])
        return False

    def run(self, argv: list[str], timeout: float = 60, user: str | None = None) -> subprocess.CompletedProcess:
        """A command inside the running container (as root, or as `user` with its groups: runuser)."""
        assert self.leader is not None
        if user is not None:
            argv = ["runuser", "-u", user, "--", *argv]
        return _run(["nsenter", "-t", str(self.leader), "-a", *argv], timeout=timeout)

    def journal(self, unit: str, lines: int = 60) -> str:
        return self.run(["journalctl", "-u", unit, "-n", str(lines), "--no-pager", "-o", "cat"]).stdout

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()  # nspawn asks the container's systemd to power off
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc is not None:
            self.log.close()
        for target in reversed(self._mounts):
            # lazily: the last of the container's mounts below it may still be going away
            subprocess.run(["umount", "-R", "-l", str(target)], capture_output=True)
        self._mounts.clear()
