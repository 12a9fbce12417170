"""A TCP proxy that makes one service's link to the broker slow and lossy (`make faults` scenario 7).

The kernel here has no netem (`tc qdisc ... netem` is "unknown"), so the link is emulated where TCP
would feel it: every chunk is held `delay_s` in each direction, and a `loss` share of chunks is held
one more retransmission timeout (what a lost segment costs TCP: it is resent, never lost), in order.
`cut()` drops every connection at once (a link that dies without a FIN reaching the far end is what
keepalive then notices).
"""

from __future__ import annotations

import heapq
import itertools
import random
import socket
import threading
import time


class NetProxy:
    def __init__(
        self, upstream: tuple[str, int], delay_s: float = 0.2, loss: float = 0.05, rto_s: float = 0.4, seed: int = 7
    ):
        self.upstream = upstream
        self.delay_s, self.loss, self.rto_s = delay_s, loss, rto_s
        self._rng = random.Random(seed)
        self._listener = socket.socket()
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind(("127.0.0.1", 0))
        self._listener.listen(16)
        self.port = self._listener.getsockname()[1]
        self._socks: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.chunks = self.retransmitted = 0
        self.refuse = False  # True: the link is down, new connections are dropped at once
        # the accepting thread (a test waits for it to block in accept())
        self.acceptor = threading.Thread(target=self._accept, daemon=True, name="netproxy-accept")
        self.acceptor.start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except OSError:
                return
            if self.refuse:
                client.close()
                continue
            try:
                server = socket.create_connection(self.upstream, timeout=5)
            except OSError:
                client.close()
                continue
            with self._lock:
                if self._stop.is_set():  # accepted while close() ran: its cut() has swapped the list already
                    client.close()
                    server.close()
                    return
                self._socks += [client, server]
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True, name="netproxy-pump").start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        due: list[tuple[float, int, bytes]] = []
        order = itertools.count()
        cond = threading.Condition()
        done = threading.Event()

        def sender() -> None:
            while True:
                with cond:
                    while not due and not done.is_set():
                        cond.wait(0.1)
                    if not due and done.is_set():
                        break
                    at, _, data = due[0]
                    wait = at - time.monotonic()
                    if wait > 0:
                        cond.wait(min(wait, 0.05))
                        continue
                    heapq.heappop(due)
                try:
                    dst.sendall(data)
                except OSError:
                    break
            try:
                dst.shutdown(socket.SHUT_WR)
            except OSError:
                pass

        threading.Thread(target=sender, daemon=True, name="netproxy-send").start()
        last = 0.0
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                data = b""
            if not data:
                done.set()
                with cond:
                    cond.notify_all()
                return
            extra = 0.0
            with self._lock:
                self.chunks += 1
                if self._rng.random() < self.loss:
                    self.retransmitted += 1
                    extra = self.rto_s
            at = max(last, time.monotonic() + self.delay_s + extra)  # in order, as TCP delivers
            last = at
            with cond:
                heapq.heappush(due, (at, next(order), data))
                cond.notify_all()

    def cut(self) -> None:
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def close(self) -> None:
        with self._lock:
            self._stop.set()
        # shutdown wakes the accept() blocked in its thread; close() alone does not (Linux): that accept()
        # would still take one more connection instead of the closed port refusing it
        try:
            self._listener.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._listener.close()
        self.acceptor.join(10)
        self.cut()
