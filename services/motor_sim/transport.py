"""The simulator's two serial-like ports: a pty (with a stable symlink) and a one-client TCP listener.

The simulator loop polls both with a selector. The pty master is non-blocking: a write that would
block (nobody reading the pty) drops the line rather than stalling the physics, as a real UART
would. The TCP client gets a short send timeout instead (see TcpPort.accept).
"""

from __future__ import annotations

import errno
import logging
import os
import socket
import tty
from pathlib import Path

from firmware_protocol import LineBuffer

log = logging.getLogger("fgc.motor_sim.transport")


class PtyPort:
    """A pty pair; the gateway opens the slave (path printed and symlinked), we keep the master."""

    def __init__(self, link: str):
        self.link = Path(link) if link else None
        self.master = -1
        self.slave = -1
        self.path = ""
        self.lines = LineBuffer()
        self.dropped = 0

    def open(self) -> str:
        self.master, self.slave = os.openpty()
        # Raw, no echo: otherwise the slave's line discipline echoes our own ST lines back to us and
        # translates CR/LF. We keep the slave open so the pty survives the gateway closing it.
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if self.link is not None:
            self.link.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.link.with_name(self.link.name + f".{os.getpid()}.tmp")
            tmp.unlink(missing_ok=True)
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)  # atomic: a reconnecting gateway never sees a missing link
        return self.path

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no slave open right now
                return b""
            raise

    def write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except BlockingIOError:
            self.dropped += 1  # nobody is draining the pty
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self.dropped += 1

    def close(self) -> None:
        if self.link is not None:
            try:
                if os.readlink(self.link) == self.path:
                    self.link.unlink()
            except OSError:
                pass
        for fd in (self.master, self.slave):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1


class TcpPort:
    """A TCP listener serving one client at a time; a new client replaces the old one, so a
    half-open connection left by a crashed host cannot lock the simulator out."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self.server: socket.socket | None = None
        self.client: socket.socket | None = None
        self.peer = ""
        self.lines = LineBuffer()
        self.dropped = 0

    def open(self) -> tuple[str, int]:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((self.host, self.port))
        srv.listen(1)
        srv.setblocking(False)
        self.server = srv
        return srv.getsockname()[:2]

    def accept(self) -> None:
        assert self.server is not None
        try:
            conn, addr = self.server.accept()
        except BlockingIOError:
            return
        if self.client is not None:
            log.warning("new TCP client %s replaces %s", addr, self.peer)
            self.drop_client()
        # blocking with a short timeout: sendall never leaves half a line behind, and a client that
        # stops reading until even loopback buffers are full is dropped rather than stalling physics
        conn.settimeout(0.2)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client, self.peer = conn, f"{addr[0]}:{addr[1]}"
        self.lines.reset()
        log.info("TCP client %s connected", self.peer)

    def read(self) -> bytes:
        if self.client is None:
            return b""
        try:
            data = self.client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            log.info("TCP client %s lost: %s", self.peer, exc)
            self.drop_client()
            return b""
        if not data:
            log.info("TCP client %s disconnected", self.peer)
            self.drop_client()
        return data

    def write(self, data: bytes) -> None:
        if self.client is None:
            return
        try:
            self.client.sendall(data)
        except OSError as exc:
            log.info("TCP client %s lost: %s", self.peer, exc)
            self.drop_client()

    def drop_client(self) -> None:
        if self.client is not None:
            self.client.close()
        self.client, self.peer = None, ""

    def close(self) -> None:
        self.drop_client()
        if self.server is not None:
            self.server.close()
            self.server = None
