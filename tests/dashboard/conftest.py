"""Fixtures of the dashboard's API tests: one real Mosquitto, the real recorder and scheduler processes,
a recorded sequence of captures published through the broker (so the recorder's own code writes the
store), real .jxl files, and the dashboard itself serving on a free port (uvicorn, in this process)."""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import imagecodecs
import numpy as np
import pytest

from fgc_common.clock import unix_ms
from fgc_common.config import load_config
from tests.dashboard.events import Sequence
from tests.harness.broker import REPO, Broker
from tests.harness.bus_probe import Probe
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml
from tests.harness.stack import Stack
from tests.harness.wait import wait_until

LABELS = ["cam0", "cam1", "cam2", "cam3"]
N_CAPTURES = 45
MAX_STREAMS = 3  # open event streams (the cap test opens one more)
YAW_LIMITS = [-150.0, 150.0]  # a heading of 200 has no yaw inside: the scheduler rejects it


def write_config(tmp: Path, broker: Broker, **overrides: Any) -> Path:
    with open(SIM_CONFIG, "rb") as f:
        cfg = tomllib.load(f)
    run = tmp / "run"
    run.mkdir(parents=True, exist_ok=True)
    base = {
        "broker": broker.client_config(),
        "motor_sim": {"pty_link": str(run / "motor-sim.pty")},
        "motor_gateway": {"port": str(run / "motor-sim.pty")},
        "camera_service": {"spool_dir": str(run / "spool"), "schema_dir": str(REPO / "schemas")},
        "encoder_worker": {"spool_dir": str(run / "spool"), "output_dir": str(tmp / "data")},
        "recorder": {"db_path": str(run / "events.sqlite"), "batch_ms": 50},
        "dashboard": {"port": 0, "login_password_file": str(run / "credentials" / "dashboard_login.password")},
    }
    cfg = deep_merge(deep_merge(cfg, base), overrides)
    broker.ensure_config_users(cfg)
    path = tmp / "rig.toml"
    path.write_text(dump_toml(cfg))
    return path


IMAGE_W, IMAGE_H = 24, 32


def write_image(path: Path, seed: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = ((np.arange(IMAGE_H * IMAGE_W).reshape(IMAGE_H, IMAGE_W) + seed * 7) % 256).astype(np.uint8)
    path.write_bytes(imagecodecs.jpegxl_encode(img, lossless=True))
    Path(str(path).replace(".jxl", ".thumb.jpg")).write_bytes(imagecodecs.jpeg8_encode(img))


@dataclass
class Recorded:
    seq: Sequence
    capture_ids: list[str]  # oldest first
    output_dir: Path
    forged: dict[str, str]  # name -> capture id of a stored event whose path leads outside output_dir


def record_sequence(probe: Probe, out: Path, outside: Path) -> Recorded:
    """Captures on a 5 x 2 grid, every camera stored, plus stored events with hostile paths."""
    seq = Sequence(start_ms=unix_ms() - 20 * 60_000)
    for lb in LABELS:
        seq.camera(lb, True)
    ids = []
    grid = [(y, p) for p in (0.0, 20.0) for y in (-60.0, -30.0, 0.0, 30.0, 60.0)]
    for i in range(N_CAPTURES):
        yaw, pitch = grid[i % len(grid)]
        cid = f"cap{i:03d}"
        seq.after(20_000)
        t = seq.capture(
            cid, yaw, pitch, LABELS if i != 7 else LABELS[:3], grid_index=i % len(grid), output_dir=str(out)
        )
        for lb in LABELS if i != 7 else LABELS[:3]:
            write_image(out / lb / f"{t}.jxl", i)
        ids.append(cid)
    for _, env, _, _ in seq.events:  # the stored events say the size write_image writes
        if env["type"] == "fgc.image.stored.v1":
            env["data"].update(width=IMAGE_W, height=IMAGE_H)
    outside.mkdir(parents=True, exist_ok=True)
    write_image(outside / "secret.jxl", 99)
    (out / "cam0").mkdir(parents=True, exist_ok=True)
    os.symlink(outside / "secret.jxl", out / "cam0" / "1.jxl")
    forged = {
        "absolute": str(outside / "secret.jxl"),
        "dotdot": str(out / "cam0" / ".." / ".." / outside.name / "secret.jxl"),
        "symlink": str(out / "cam0" / "1.jxl"),
    }
    forged_ids = {}
    for name, path in forged.items():
        cid = f"forged-{name}"
        env = seq.stored(cid, "cam0", seq.now, output_dir=str(out))
        env["data"]["path"] = path
        env["data"]["thumbnail_path"] = path.replace(".jxl", ".thumb.jpg")
        forged_ids[name] = cid
    for topic, env, retained, _ in seq.events:
        probe.send_raw(topic, json.dumps(env), retain=retained)
    return Recorded(seq, ids, out, forged_ids)


@dataclass
class Running:
    url: str
    dash: Any
    recorded: Recorded
    broker: Broker
    probe: Probe
    config: Path
    password: str

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=15)

    def login(self, client: httpx.Client) -> str:
        r = client.post("/api/login", json={"password": self.password}, headers={"Origin": self.url})
        assert r.status_code == 200, r.text
        return r.json()["csrf"]


@pytest.fixture(scope="module")
def running(tmp_path_factory) -> Iterator[Running]:
    from dashboard.config import DashboardSettings
    from dashboard.service import build

    tmp = tmp_path_factory.mktemp("dashboard")
    broker = Broker(tmp / "mosquitto").start()
    probe = Probe(broker.host, broker.port, client_id="fgc-test-dashboard-probe")
    cfg_path = write_config(
        tmp,
        broker,
        scheduler={"yaw_limits_deg": YAW_LIMITS, "restore_wait_s": 0.5, "active": False},
        motor_gateway={"yaw": {"min_deg": YAW_LIMITS[0], "max_deg": YAW_LIMITS[1]}},
        dashboard={"max_streams": MAX_STREAMS},
    )
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("FGC_CONFIG", None)
    stack = Stack(cfg_path, tmp / "logs", env)
    dash = None
    try:
        stack.start("recorder")
        probe.wait_type("fgc.service.status.v1", timeout=20, where=lambda m: m.topic.endswith("/recorder/status"))
        recorded = record_sequence(probe, tmp / "data", tmp / "outside")
        stack.start("scheduler")
        probe.wait_type("fgc.scheduler.state.v1", timeout=20)
        from recorder import query

        def stored_all() -> bool:
            try:
                conn = query.connect(tmp / "run" / "events.sqlite")
            except query.QueryError:
                return False
            try:
                return query.count_events(conn, types=["fgc.image.stored.v1"]) >= N_CAPTURES * 4 - 1 + 3
            finally:
                conn.close()

        wait_until(stored_all, 30, "the recorder to store the sequence")
        cfg = load_config("dashboard", DashboardSettings, cfg_path)
        dash = build(cfg)
        dash.start()
        url = f"http://127.0.0.1:{dash.port}"
        wait_until(
            lambda: dash.bus.connected.is_set() and dash.control_bus.connected.is_set(), 15, "the dashboard's bus"
        )
        wait_until(lambda: httpx.get(url + "/healthz").status_code == 200, 15, "/healthz 200")
        password = Path(cfg.service.login_password_file).read_text().strip()
        yield Running(url, dash, recorded, broker, probe, cfg_path, password)
    finally:
        if dash is not None:
            dash.stop()
        stack.stop_all()
        probe.close()
        broker.stop()
