"""[camera_service] stream_buffers and packet_socket against real fake cameras: a lean stream (two buffers,
a plain UDP socket) still delivers every frame whole, and the packet socket is there or not as configured.
What it saves in RSS is measured in benchmarks/pipeline_bench.py, not asserted here."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

from .test_camera_service import check_spool_frame

pytestmark = pytest.mark.integration

LEAN = {"stream_buffers": 2, "packet_socket": False}


def packet_rings(pid: int) -> list[str]:
    """The mapped AF_PACKET receive rings of a process: Aravis maps one per GigE Vision stream."""
    return [ln for ln in Path(f"/proc/{pid}/maps").read_text().splitlines() if "socket:[" in ln]


def can_use_packet_sockets() -> bool:
    # Aravis opens an AF_PACKET socket only with CAP_NET_RAW (bit 13 of the effective set)
    for ln in Path("/proc/self/status").read_text().splitlines():
        if ln.startswith("CapEff:"):
            return bool(int(ln.split()[1], 16) & (1 << 13))
    return os.geteuid() == 0


@pytest.mark.timeout(120)
def test_two_buffers_without_packet_socket_deliver_every_frame_whole(camera_rig, reference_tables):
    rig = camera_rig(["Mono8", "Mono16", "RGB8"], width=640, height=480, service=LEAN)
    pid = rig.stack.procs["camera_service"].pid
    ids = [f"lean-{i:02d}" for i in range(20)]
    for i, cid in enumerate(ids):
        rig.trigger(cid, yaw=i * 2.0)
        rig.wait_frames(cid, 3, timeout=10)
    assert not rig.errors(), [e.data for e in rig.errors()]
    by_label = {e["label"]: e for e in rig.entries}
    frames = [f for f in rig.frames() if f.data["capture_id"] in ids]
    assert sorted((f.data["capture_id"], f.data["label"]) for f in frames) == sorted(
        (cid, lb) for cid in ids for lb in rig.labels
    )
    for f in frames:
        check_spool_frame(f.data, by_label[f.data["label"]], reference_tables)
    assert packet_rings(pid) == [], "packet_socket = false, yet a packet ring is mapped"
    rig.probe.wait_for(
        lambda _: all((s := rig.status(lb)) and s["stats"]["frames"] >= len(ids) for lb in rig.labels),
        10,
        "camera status counting every frame",
    )
    for lb in rig.labels:
        stats = rig.status(lb)["stats"]
        assert stats["underruns"] == 0 and stats["timeouts"] == 0, stats
    rig.assert_all_valid()


@pytest.mark.timeout(60)
def test_packet_socket_true_uses_the_packet_ring_when_it_may(camera_rig):
    if not can_use_packet_sockets():
        pytest.skip("no CAP_NET_RAW: Aravis falls back to a UDP socket whatever packet_socket says")
    rig = camera_rig(["Mono8", "Mono8"], width=320, height=240, service={"packet_socket": True})
    pid = rig.stack.procs["camera_service"].pid
    rig.trigger("ring-0")
    rig.wait_frames("ring-0", 2)
    assert len(packet_rings(pid)) == len(rig.labels), packet_rings(pid)
    assert not rig.errors(), [e.data for e in rig.errors()]


def udp_receive_buffers(pid: int) -> list[int]:
    """SO_RCVBUF (as the kernel keeps it: twice what was asked) of every UDP socket of a process, from
    `ss -m`, which prints each socket's line and then its skmem:(...,rb<bytes>,...) line."""
    out = subprocess.run(["ss", "-u", "-a", "-m", "-n", "-p"], capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    sizes = []
    for line, after in zip(lines, lines[1:]):
        if f"pid={pid}," in line and (m := re.search(r"\brb(\d+)", after)):
            sizes.append(int(m.group(1)))
    return sizes


@pytest.mark.timeout(60)
def test_the_default_stream_is_a_udp_socket_with_room_for_several_frames(camera_rig):
    """No packet ring by default (docs/performance.md: Aravis' ring takes in the interface's traffic before
    its filter is attached), and the stream socket's receive buffer is asked for four frames, at least
    4 MiB: the kernel grants the lesser of that and net.core.rmem_max, and keeps twice it."""
    rig = camera_rig(["Mono8"], width=64, height=48)
    pid = rig.stack.procs["camera_service"].pid
    rig.trigger("udp-0")
    rig.wait_frames("udp-0", 1)
    assert packet_rings(pid) == [], packet_rings(pid)
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    assert 2 * min(4 << 20, rmem_max) in udp_receive_buffers(pid), (rmem_max, udp_receive_buffers(pid))
    assert not rig.errors(), [e.data for e in rig.errors()]
