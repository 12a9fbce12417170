"""How the gateway opens a port: DTR/RTS never raised, a second gateway on the same device refused.
(The gateway against a fake firmware on a pty the test owns is in test_shell.py.)"""

from __future__ import annotations

import os
import tty

import pytest
import serial

from motor_gateway import link

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


@pytest.fixture
def fake_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def test_port_is_created_with_dtr_and_rts_low_before_open(fake_pty):
    _, path = fake_pty
    for url in (path, "socket://127.0.0.1:9"):
        port = link.make_port(url, 115200)
        assert not port.is_open
        assert port.dtr is False and port.rts is False
    port = link.open_port(path, 115200)
    try:
        assert port.is_open and port.dtr is False and port.rts is False
        with pytest.raises(serial.SerialException, match="exclusively lock"):
            link.open_port(path, 115200)  # a second gateway on the same device is refused
    finally:
        port.close()
