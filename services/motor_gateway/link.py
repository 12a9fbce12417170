"""The serial link: open a pyserial port without touching DTR/RTS, read whatever arrived, write lines."""

from __future__ import annotations

import logging
import select

import serial

log = logging.getLogger("fgc.motor_gateway.link")

POLL_S = 0.1


class LinkLost(Exception):
    """The port is gone (closed pty, TCP reset, unplugged adapter, silent firmware)."""


def make_port(url: str, baudrate: int) -> serial.Serial:
    """An unopened port with DTR and RTS already false.

    pyserial raises DTR when it opens a port by default, and on many boards DTR is wired to reset
    (grbl-Mega-5X #279): create the port unopened, set both lines false, then open.
    """
    # exclusive (flock) on a device: a second gateway on the same port would interleave commands
    port = serial.serial_for_url(url, baudrate, exclusive=None if "://" in url else True, do_not_open=True)
    port.dtr = False
    port.rts = False
    port.timeout = 0  # reads return what is there; we wait with select on fileno()
    port.write_timeout = 1.0  # a peer that stops reading must not block a command forever
    return port


def open_port(url: str, baudrate: int) -> serial.Serial:
    port = make_port(url, baudrate)
    port.open()
    try:
        port.reset_input_buffer()  # lines queued before we opened are stale
    except (serial.SerialException, OSError):
        pass
    return port


def read_some(port: serial.Serial, timeout: float = POLL_S) -> bytes:
    """Wait up to timeout for input and return what is there (b'' on timeout); LinkLost when gone."""
    try:
        fd = port.fileno()
    except (AttributeError, NotImplementedError, serial.SerialException):
        fd = None
    try:
        if fd is not None:
            ready, _, _ = select.select([fd], [], [], timeout)
            if not ready:
                return b""
            data = port.read(4096)
            if not data:
                # readable yet empty: the peer hung up (pyserial raises on most, not all, handlers)
                raise LinkLost("port readable but returned no data (peer closed)")
            return data
        data = port.read(4096)
        if not data:
            select.select([], [], [], timeout)  # a handler without fileno: poll
        return data
    except (serial.SerialException, OSError) as exc:
        raise LinkLost(str(exc) or type(exc).__name__) from exc


def write_line(port: serial.Serial, data: bytes) -> None:
    try:
        port.write(data)
    except (serial.SerialException, OSError) as exc:
        raise LinkLost(f"write failed: {exc}") from exc
