"""The slow, lossy link of scenario 7 (tests/faults/netproxy.py) on its own: bytes go through, and a
closed proxy takes no more connections and closes every one it had."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from tests.harness.wait import wait_until

from .netproxy import NetProxy


def in_accept(proxy: NetProxy) -> bool:
    """Its accepting thread is blocked in accept() (the kernel's wait channel of that thread)."""
    return Path(f"/proc/self/task/{proxy.acceptor.native_id}/wchan").read_text() == "inet_csk_accept"


def test_a_closed_proxy_takes_no_more_connections_and_closes_its_own():
    with socket.create_server(("127.0.0.1", 0)) as upstream:
        proxy = NetProxy(upstream.getsockname(), delay_s=0.0, loss=0.0)
        try:
            with socket.create_connection(("127.0.0.1", proxy.port), timeout=10) as near:
                far, _ = upstream.accept()
                with far:
                    far.settimeout(10)
                    near.sendall(b"x")
                    assert far.recv(1) == b"x"  # through the proxy
                    # closing a listener does not wake an accept() blocked on it (Linux): close() must
                    wait_until(lambda: in_accept(proxy), 10, "the proxy waiting for its next connection")
                    proxy.close()
                    assert not proxy.acceptor.is_alive()
                    assert far.recv(1) == b""  # the proxy closed its side of the upstream link
            with pytest.raises(ConnectionRefusedError):
                socket.create_connection(("127.0.0.1", proxy.port), timeout=10).close()
        finally:
            proxy.close()
