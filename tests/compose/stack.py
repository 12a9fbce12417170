"""Helpers of `make test-compose`: one compose project (free ports, FGC_TEST_NET camera addresses), the
docker CLI calls it needs, and a mosquitto_sub watcher that collects events seen from outside the stack.

Not collected by pytest (no test_ prefix): tests/compose/stack_check.py drives it.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.harness.wait import wait_until

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "deploy" / "compose.yaml"
IMAGES = ("broker", "python", "camera-service", "fake-camera")


class CheckFailed(AssertionError):
    """A check of the compose run failed; the message says which and what was seen."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def compose_command() -> list[str]:
    """`docker compose` (v2 plugin) or Debian's docker-compose 1.29 as the fallback."""
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    raise CheckFailed("no compose CLI (deploy/scripts/docker-engine.sh installs one)")


def camera_net() -> str:
    """127.0.<FGC_TEST_NET>: never the 127.0.0.x of `make run`; 127.0.250 when FGC_TEST_NET is unset or 0."""
    n = int(os.environ.get("FGC_TEST_NET", "0") or 0)
    if not 0 <= n <= 254:
        raise CheckFailed(f"FGC_TEST_NET must be 0..254, got {n}")
    return f"127.0.{n or 250}"


def wait_for(what: str, predicate: Callable[[], Any], timeout: float, every: float = 0.5) -> Any:
    try:
        return wait_until(predicate, timeout, what, interval=every)
    except AssertionError:
        raise CheckFailed(f"timed out after {timeout:.0f} s waiting for {what}") from None


def docker(*args: str, check: bool = True, timeout: float = 120) -> str:
    done = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)
    if check and done.returncode != 0:
        raise CheckFailed(f"docker {' '.join(args)} failed ({done.returncode}): {done.stderr.strip()[-800:]}")
    return done.stdout


@dataclass
class Project:
    """One compose project of deploy/compose.yaml with its own name, ports, addresses and image tag."""

    name: str
    env: dict[str, str]
    files: list[Path] = field(default_factory=lambda: [COMPOSE_FILE])
    profiles: tuple[str, ...] = ("sim",)

    def base(self, compose_file: Path | None = None) -> list[str]:
        files = [compose_file or self.files[0], *self.files[1:]]
        args = [*compose_command(), "-p", self.name]
        for f in files:
            args += ["-f", str(f)]
        for p in self.profiles:
            args += ["--profile", p]
        return args

    def run(self, *args: str, compose_file: Path | None = None, timeout: float = 900, quiet: bool = True) -> str:
        env = {**os.environ, **self.env}
        done = subprocess.run(
            [*self.base(compose_file), *args],
            env=env,
            text=True,
            timeout=timeout,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        if done.returncode != 0:
            raise CheckFailed(f"compose {' '.join(args)} failed ({done.returncode}):\n{done.stdout[-3000:]}")
        if not quiet:
            print(done.stdout, end="")
        return done.stdout

    def containers(self, service: str) -> list[str]:
        return self.run("ps", "-q", service).split()

    def inspect(self, container: str) -> dict:
        return json.loads(docker("inspect", container))[0]

    def health(self) -> dict[str, str]:
        """service-N -> 'healthy' | 'unhealthy' | 'starting' | 'running' (no health check) | exit state."""
        out = {}
        for cid in self.run("ps", "-a", "-q").split():
            info = self.inspect(cid)
            labels = info["Config"]["Labels"]
            key = f"{labels['com.docker.compose.service']}-{labels['com.docker.compose.container-number']}"
            state = info["State"]
            out[key] = state.get("Health", {}).get("Status") or state["Status"]
        return out

    def volume_path(self, volume: str) -> Path:
        return Path(docker("volume", "inspect", "-f", "{{.Mountpoint}}", f"{self.name}_{volume}").strip())

    def logs(self, service: str, tail: int = 30) -> str:
        try:
            return self.run("logs", "--no-color", "--tail", str(tail), service, timeout=60)
        except CheckFailed as exc:
            return str(exc)


class Watcher:
    """mosquitto_sub on the stack's broker, from the host: every message of the given topics, parsed."""

    def __init__(self, port: int, topics: list[str], auth: list[str]):
        args = ["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), *auth, "-q", "1", "-v"]
        for t in topics:
            args += ["-t", t]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.messages: list[tuple[float, str, dict]] = []
        self.bad_lines = 0
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            topic, _, payload = line.rstrip("\n").partition(" ")
            try:
                event = json.loads(payload)
            except ValueError:
                self.bad_lines += 1
                continue
            with self._lock:
                self.messages.append((time.monotonic(), topic, event))

    def events(self, suffix: str, since: float = 0.0) -> list[tuple[float, dict]]:
        """(arrival, envelope) of every message whose topic ends with suffix (e.g. '/frame')."""
        with self._lock:
            return [(t, e) for t, topic, e in self.messages if topic.endswith(suffix) and t >= since]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def retained_text(port: int, topic: str, auth: list[str], timeout: float = 5) -> str | None:
    """The retained message on topic (one mosquitto_sub round trip); None when there is none (or no broker)."""
    done = subprocess.run(
        ["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), *auth, "-t", topic, "-C", "1", "-W", str(int(timeout))],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0 or not done.stdout.strip():
        return None
    return done.stdout.splitlines()[0]


def retained(port: int, topic: str, auth: list[str], timeout: float = 5) -> dict | None:
    """The retained event on topic, parsed."""
    text = retained_text(port, topic, auth, timeout)
    return None if text is None else json.loads(text)


def login(credentials: Path, user: str) -> list[str]:
    """mosquitto_sub arguments to log in as `user` (its password file in `credentials`)."""
    return ["-u", user, "-P", (credentials / f"{user}.password").read_text().strip()]


def broker_answers(port: int, auth: list[str]) -> bool:
    """An MQTT round trip as `auth`'s user: connect, subscribe, the broker's SUBACK (mosquitto_sub -E)."""
    done = subprocess.run(
        ["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), *auth, "-t", "fgc/health/check", "-E", "-W", "2"],
        capture_output=True,
    )
    return done.returncode == 0


def image_size(ref: str) -> int:
    return int(docker("image", "inspect", "-f", "{{.Size}}", ref).strip())


def report(name: str, figures: dict[str, str], started: float, ok: bool) -> int:
    """A check's last lines: its figures (the total added), PASSED or FAILED; the exit code."""
    figures[f"{name} total"] = f"{time.monotonic() - started:.0f} s"
    width = max(len(key) for key in figures)
    print(f"\n{name} figures")
    for key, value in figures.items():
        print(f"  {key:{width}} {value}")
    print(f"{name}:", "PASSED" if ok else "FAILED")
    return 0 if ok else 1
