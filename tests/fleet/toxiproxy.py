"""toxiproxy (Shopify/toxiproxy v2.11.0, built by deploy/scripts/setup-site.sh) in front of every link of a
simulated rig: its server on a free port, one proxy a link, and the faults the fleet tests inject."""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import httpx

from tests.harness.broker import free_port, wait_port
from tests.harness.procs import kill_process, stop_process


def toxiproxy_binary() -> str | None:
    here = Path(sys.executable).parent / "toxiproxy-server"
    return str(here) if here.is_file() else shutil.which("toxiproxy-server")


@dataclass
class Proxy:
    api: httpx.Client
    name: str
    listen: int
    upstream: int

    def enable(self, on: bool = True) -> None:
        """Off: the proxy refuses new connections and closes the open ones (a link down)."""
        self.api.post(f"/proxies/{self.name}", json={"enabled": on}).raise_for_status()

    def toxic(self, name: str, kind: str, stream: str = "downstream", toxicity: float = 1.0, **attributes) -> None:
        body = {"name": name, "type": kind, "stream": stream, "toxicity": toxicity, "attributes": attributes}
        self.api.post(f"/proxies/{self.name}/toxics", json=body).raise_for_status()

    def clear(self) -> None:
        for t in self.api.get(f"/proxies/{self.name}/toxics").json():
            self.api.delete(f"/proxies/{self.name}/toxics/{t['name']}").raise_for_status()


class Toxiproxy:
    def __init__(self, logdir: Path):
        binary = toxiproxy_binary()
        if binary is None:
            raise RuntimeError("toxiproxy-server not installed (deploy/scripts/setup-site.sh)")
        self.port = free_port()
        logdir.mkdir(parents=True, exist_ok=True)
        self.log = open(logdir / "toxiproxy.log", "ab")
        self.proc = subprocess.Popen(
            [binary, "-host", "127.0.0.1", "-port", str(self.port)], stdout=self.log, stderr=subprocess.STDOUT
        )
        wait_port("127.0.0.1", self.port)
        self.api = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=10)
        self.proxies: dict[str, Proxy] = {}

    def proxy(self, name: str, upstream: int) -> Proxy:
        listen = free_port()
        body = {"name": name, "listen": f"127.0.0.1:{listen}", "upstream": f"127.0.0.1:{upstream}", "enabled": True}
        self.api.post("/proxies", json=body).raise_for_status()
        p = Proxy(self.api, name, listen, upstream)
        self.proxies[name] = p
        return p

    def stop(self) -> None:
        self.api.close()
        stop_process(self.proc)
        kill_process(self.proc)
        self.log.close()
