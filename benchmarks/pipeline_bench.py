"""Benchmark, target 3: trigger -> CamEvent at full resolution, with a per-stage breakdown, and the ceiling.

Real processes: Mosquitto, four Aravis fake cameras at 2048x2048 (the fake camera's largest frame;
Mono8, Mono8, Mono16, RGB8 as config/sim.toml), the C++ camera-service (spool on tmpfs), one and then two
encoder-workers (lossless effort 3, output on disk).
  camera    the camera-service alone (this client deletes each spool file when its frame event comes):
            trigger -> frame event per camera, frames/s with two captures in flight, its memory against
            its stream buffers (4 per camera) x frame size; then restarted with the leaner streams of
            LEAN ([camera_service] stream_buffers = 2, with and without the packet socket) for a few
            captures each: its memory again, and the frames each delivered
  captures  one trigger at a time, as the scheduler sends them: trigger -> the capture's last CamEvent,
            and per frame trigger -> frame in spool -> encode start -> stored -> announced from the events'
            own timestamps; held against the target's bound, 1.2 x (slowest camera delivery + the capture's
            encode time / workers), per capture
  ceiling   motor-sim, gateway and scheduler drive zero-length moves (one waypoint, settle 0, interval
            0.01 s) for a while: captures per minute triggered and stored

usage: .venv/bin/python benchmarks/pipeline_bench.py [--captures 8] [--ceiling-s 20]
"""

from __future__ import annotations

import os
import time
from datetime import datetime
from pathlib import Path

from _profile import PerfSampler, Sampler, print_summary, summarise
from _report import Report, scaled, suite_args
from _rig import (
    CAMERA_BINARY,
    BenchClient,
    Broker,
    Msg,
    Stack,
    camera_tables,
    encoder_user,
    memory_mib,
    remove,
    rig_config,
    skip_reason,
    start_fake_cameras,
    workdir,
)
from _stats import fmt_summary, summary

FORMATS = ["Mono8", "Mono8", "Mono16", "RGB8"]
BYTES_PER_PIXEL = {"Mono8": 1, "Mono16": 2, "RGB8": 3}
SIDE = 2048
STREAM_BUFFERS = 4  # the default of [camera_service] stream_buffers
# leaner streams: two buffers a camera, without and with Aravis' packet ring
LEAN = {
    "lean": {"stream_buffers": 2, "packet_socket": False},
    "lean_ring": {"stream_buffers": 2, "packet_socket": True},
}
RING_MIB = 32  # Aravis GV stream packet-socket ring per camera (measured in /proc/<pid>/smaps: socket:[...])
BASE_MIB = 15  # the service with no camera: code, libraries, heap
LABELS = [f"cam{i}" for i in range(4)]


def envelope_ms(m: Msg) -> float:
    return datetime.fromisoformat(m.env["time"].replace("Z", "+00:00")).timestamp() * 1000.0


def trigger(bus: BenchClient, cid: str) -> float:
    """Publish a trigger; returns its wall-clock time in ms."""
    at = time.time() * 1000.0
    bus.send(
        "fgc/rig1/camera/cmd/trigger",
        "fgc.camera.trigger.v1",
        {"capture_id": cid, "unix_ms": int(at), "yaw_deg": 0.0, "pitch_deg": 0.0},
    )
    return at


def by_capture(msgs: list[Msg]) -> dict[str, list[Msg]]:
    out: dict[str, list[Msg]] = {}
    for m in msgs:
        out.setdefault(m.data.get("capture_id"), []).append(m)
    return out


def finished(bus: BenchClient, cid: str, event_type: str) -> bool:
    got = {m.data["label"] for m in bus.by_type.get(event_type, []) if m.data.get("capture_id") == cid}
    failed = [m for m in bus.by_type.get("fgc.error.v1", []) if m.data.get("capture_id") == cid]
    return len(got) + len(failed) >= len(LABELS)


def drain_spool(m: Msg) -> None:
    """No encoder runs in the camera phases: delete each frame as it is announced, so the spool stays empty."""
    if m.type == "fgc.camera.frame.v1":
        try:
            os.unlink(m.data["spool_path"])
        except OSError:
            pass


# ---- phase 1: the camera-service alone ----------------------------------------------------------------
def camera_phase(bus: BenchClient, pid: int, triggers: int, seconds: float) -> dict:
    bus.hooks.append(drain_spool)
    rss_idle = memory_mib(pid)
    sent = {}
    for i in range(triggers):
        cid = f"cam-{i}"
        sent[cid] = trigger(bus, cid)
        bus.wait(lambda: finished(bus, cid, "fgc.camera.frame.v1"), 15, f"frames of {cid}")
    lat = {lb: [] for lb in LABELS}
    for cid, frames in by_capture(bus.of("fgc.camera.frame.v1")).items():
        for f in frames:
            if cid in sent:
                lat[f.data["label"]].append(f.wall_ms - sent[cid])
    t0, n, inflight = time.monotonic(), 0, []
    while time.monotonic() - t0 < seconds:
        cid = f"tp-{n}"
        trigger(bus, cid)
        inflight.append(cid)
        n += 1
        if len(inflight) >= 2:
            first = inflight.pop(0)
            bus.wait(lambda: finished(bus, first, "fgc.camera.frame.v1"), 15, f"frames of {first}")
    for cid in inflight:
        bus.wait(lambda: finished(bus, cid, "fgc.camera.frame.v1"), 15, f"frames of {cid}")
    elapsed = time.monotonic() - t0
    frames = sum(1 for m in bus.of("fgc.camera.frame.v1") if m.data["capture_id"].startswith("tp-"))
    bus.hooks.remove(drain_spool)
    return {
        "latency": {lb: summary(v) for lb, v in lat.items()},
        "all": summary([x for v in lat.values() for x in v]),
        "frames_per_s": round(frames / elapsed, 2),
        "mb_per_s": round(frames / elapsed * sum(BYTES_PER_PIXEL[f] for f in FORMATS) / 4 * SIDE * SIDE / 1e6, 1),
        "rss_idle": rss_idle,
        "rss_after": memory_mib(pid),
        "errors": len(bus.of("fgc.error.v1")),
    }


def lean_phase(bus: BenchClient, stack: Stack, captures: int, prefix: str = "lean") -> dict:
    """The camera-service restarted with a leaner stream: a few captures, then its memory."""
    since = time.time() * 1000
    proc = stack.start("camera_service")
    bus.wait(
        lambda: (
            {
                m.data["label"]
                for m in bus.by_type.get("fgc.camera.status.v1", [])
                if m.data["online"] and m.wall_ms >= since
            }
            >= set(LABELS)
        ),
        60,
        f"4 cameras online ({prefix})",
    )

    bus.hooks.append(drain_spool)
    for i in range(captures):
        cid = f"{prefix}-{i}"
        trigger(bus, cid)
        bus.wait(lambda: finished(bus, cid, "fgc.camera.frame.v1"), 15, f"frames of {cid}")
    bus.hooks.remove(drain_spool)
    frames = sum(1 for m in bus.of("fgc.camera.frame.v1") if m.data["capture_id"].startswith(prefix + "-"))
    errors = [m.data for m in bus.of("fgc.error.v1") if str(m.data.get("capture_id", "")).startswith(prefix + "-")]
    codes: dict[str, int] = {}
    for e in errors:
        codes[e["code"]] = codes.get(e["code"], 0) + 1
    return {
        "captures": captures,
        "frames": frames,
        "errors": len(errors),
        "error_codes": codes,
        "rss": memory_mib(proc.pid),
    }


# ---- phase 2: sequential captures through the encoder-workers -----------------------------------------------
def capture_phase(bus: BenchClient, workers: int, captures: int) -> dict:
    sent: dict[str, float] = {}
    for i in range(captures):
        cid = f"w{workers}-{i}"
        sent[cid] = trigger(bus, cid)
        bus.wait(lambda: finished(bus, cid, "fgc.image.stored.v1"), 60, f"CamEvents of {cid}")
    frames = by_capture([m for m in bus.of("fgc.camera.frame.v1") if m.data["capture_id"] in sent])
    stored = by_capture([m for m in bus.of("fgc.image.stored.v1") if m.data["capture_id"] in sent])
    stages = {k: [] for k in ("delivery", "queue", "encode_write", "announce")}
    e2e, bounds, ratios, per_format = [], [], [], {}
    split_ratios = []  # against the bound of the split the broker made: each worker's own encode time
    for cid, t0 in sent.items():
        spool_at = {f.data["label"]: envelope_ms(f) for f in frames.get(cid, [])}
        cams = stored.get(cid, [])
        if len(cams) < len(LABELS):
            continue
        busy = []
        per_worker: dict[str, float] = {}
        for s in cams:
            d, lb = s.data, s.data["label"]
            start = d.get("encode_started_unix_ms")
            stored_at = envelope_ms(s)
            delivery = spool_at.get(lb, float("nan")) - t0
            stages["delivery"].append(delivery)
            if start is not None:
                stages["queue"].append(start - spool_at.get(lb, float("nan")))
                stages["encode_write"].append(stored_at - start)
                busy.append(stored_at - start)
                per_worker[d.get("worker", "?")] = per_worker.get(d.get("worker", "?"), 0.0) + stored_at - start
                per_format.setdefault(d["source_pixel_format"], []).append(stored_at - start)
            stages["announce"].append(s.wall_ms - stored_at)
        last = max(s.wall_ms for s in cams) - t0
        e2e.append(last)
        if len(busy) == len(LABELS):
            slowest = max(spool_at[lb] - t0 for lb in LABELS if lb in spool_at)
            bound = slowest + sum(busy) / workers
            bounds.append(bound)
            ratios.append(last / bound)
            split_ratios.append(last / (slowest + max(per_worker.values())))
    return {
        "e2e": summary(e2e),
        "bound": summary(bounds),
        "ratio": summary(ratios, 3),
        "ratio_split": summary(split_ratios, 3),
        "stages": {k: summary(v) for k, v in stages.items()},
        "encode_write_by_format": {k: summary(v) for k, v in per_format.items()},
    }


# ---- phase 3: the scheduler's loop with zero-length moves -------------------------------------------------
def ceiling_phase(bus: BenchClient, stack: Stack, seconds: float) -> dict:
    for name in ("motor_sim", "motor_gateway", "scheduler"):
        stack.start(name)
    bus.wait(lambda: len(bus.by_type.get("fgc.camera.trigger.v1", [])) >= 2, 60, "the scheduler's first captures")
    time.sleep(min(5.0, seconds / 4))  # let the encoders' backlog build: the steady state is encode-bound
    t0, wall0 = time.monotonic(), time.time() * 1000
    n_trig = len(bus.of("fgc.camera.trigger.v1"))
    time.sleep(seconds)
    elapsed = time.monotonic() - t0
    wall1 = wall0 + elapsed * 1000
    triggers = len(bus.of("fgc.camera.trigger.v1")) - n_trig
    stored = [m for m in bus.of("fgc.image.stored.v1") if wall0 <= m.wall_ms <= wall1]
    for name in ("scheduler", "motor_gateway", "motor_sim"):
        stack.stop(name)
    return {
        "seconds": round(elapsed, 1),
        "triggers_per_min": round(triggers / elapsed * 60, 1),
        "stored_captures_per_min": round(len(stored) / len(LABELS) / elapsed * 60, 1),
    }


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--captures", type=int, default=8)
    ap.add_argument("--ceiling-s", type=float, default=20.0)
    ap.add_argument(
        "--profile", type=Path, help="perf the camera-service, py-spy the encoder-worker, into this directory"
    )
    args = ap.parse_args()
    rep = Report("pipeline")
    reason = skip_reason() or (None if CAMERA_BINARY.exists() else f"{CAMERA_BINARY} not built")
    if reason:
        rep.add("pipeline.skipped", f"pipeline not measured: {reason}", None)
        rep.write(args.json)
        return
    work, shm = workdir("pipeline"), workdir("pipeline-spool", shm=True)
    broker = Broker(work / "mosquitto").start()
    cams = start_fake_cameras(4, first=31, serial_prefix="FGC-PIPE-", logdir=work / "logs")
    spool_dir = shm / "spool"
    config = rig_config(
        work,
        broker,
        camera_service={
            "spool_dir": str(spool_dir),
            # the packet ring, as the figures in docs/performance.md were taken: the UDP default needs
            # net.core.rmem_max of twice a 12 MiB frame (docs/deploy.md), more than this machine allows
            "packet_socket": True,
            "cameras": camera_tables([c.host for c in cams], FORMATS, SIDE, SIDE),
        },
        encoder_worker={"spool_dir": str(spool_dir), "effort": 3, "lossless": True, "threads": 2},
        motor_sim={"telemetry_hz": 100, "yaw": {"standstill_ms": 0}, "pitch": {"standstill_ms": 0}},
        scheduler={
            "interval_s": 0.01,
            "settle_ms": 0,
            "restore_state": False,
            "restore_wait_s": 0.0,
            "trigger_timeout_s": 20.0,
            "grid": {"yaw_deg": [0.0], "pitch_deg": [0.0]},
        },
    )
    stack = Stack(config, work / "logs")
    env2 = dict(os.environ, FGC_ENCODER_WORKER__INSTANCE="bench2")
    encoder_user(broker, "bench2")  # the second worker logs in as encoder_worker_bench2
    second = Stack(config, work / "logs2", env=env2)
    bus = BenchClient(broker, client_id="bench-pipeline")
    results: dict = {}
    try:
        cam_proc = stack.start("camera_service")
        bus.wait(
            lambda: (
                {m.data["label"] for m in bus.by_type.get("fgc.camera.status.v1", []) if m.data["online"]}
                >= set(LABELS)
            ),
            60,
            "4 cameras online",
        )
        results["camera_rss_online"] = memory_mib(cam_proc.pid)
        perf = PerfSampler(cam_proc.pid, args.profile / "camera-service.perf").start() if args.profile else None
        results["camera"] = camera_phase(bus, cam_proc.pid, scaled(20, args.scale, 3), 8 * args.scale)
        if perf is not None:
            results["camera_profile"] = perf.stop()
            print("profile camera-service (perf, self time by library and symbol):")
            print("\n".join("  " + ln for ln in results["camera_profile"]))
        for workers in (1, 2):
            stack.start("encoder_worker")
            if workers == 2:
                second.start("encoder_worker")
            bus.wait(
                lambda: (
                    sum(
                        1
                        for m in bus.by_type.get("fgc.service.status.v1", [])
                        if m.data.get("service", "").startswith("encoder_worker") and m.data["state"] == "online"
                    )
                    >= workers
                ),
                30,
                f"{workers} encoder-workers online",
            )
            spy = None
            if args.profile and workers == 1:
                spy = Sampler(stack.procs["encoder_worker"].pid, args.profile / "encoder-worker.txt").start()
            res = capture_phase(bus, workers, scaled(args.captures, args.scale, 3))
            if spy is not None and (out := spy.stop()) is not None:
                res["profile"] = summarise(out)
                print_summary("encoder-worker (captures at 2048x2048, lossless e3)", res["profile"])
            res["ceiling"] = ceiling_phase(bus, stack, args.ceiling_s * args.scale)
            res["encoder_rss"] = memory_mib(stack.procs["encoder_worker"].pid)  # peak = full-size frames
            results[f"workers_{workers}"] = res
            second.stop_all()
            stack.stop("encoder_worker")
            for p in spool_dir.glob("*.frame"):  # the ceiling's backlog: not part of the next phase
                p.unlink()
        results["camera"]["rss_end"] = memory_mib(cam_proc.pid)
        stack.stop("camera_service")
        for name, keys in LEAN.items():
            lean_config = rig_config(
                work / name,
                broker,
                camera_service={
                    **keys,
                    "spool_dir": str(spool_dir),
                    "cameras": camera_tables([c.host for c in cams], FORMATS, SIDE, SIDE),
                },
            )
            lean = Stack(lean_config, work / f"logs-{name}")
            try:
                results[f"camera_{name}"] = lean_phase(bus, lean, scaled(5, args.scale, 3), prefix=name)
            finally:
                lean.stop_all()
    finally:
        bus.close()
        second.stop_all()
        stack.stop_all()
        cams.stop_all()
        broker.stop()
        remove(work)
        remove(shm)
    report(rep, results)
    rep.write(args.json)


def report(rep: Report, r: dict) -> None:
    c = r["camera"]
    payload = sum(BYTES_PER_PIXEL[f] * SIDE * SIDE for f in FORMATS) / 2**20
    print(f"camera-service alone, 4 x {SIDE}x{SIDE} ({', '.join(FORMATS)}):")
    print(f"  trigger -> frame event, all cameras: {fmt_summary(c['all'])}")
    for lb, s in c["latency"].items():
        print(f"    {lb}: {fmt_summary(s)}")
    print(f"  {c['frames_per_s']} frames/s with two captures in flight ({c['mb_per_s']} MB/s)")
    buffers = STREAM_BUFFERS * payload
    end = c["rss_end"]
    # what the camera-service holds: code and libraries, the heap, and per camera Aravis' AF_PACKET receive
    # ring (32 MiB, mapped: counted as RssFile; only with CAP_NET_RAW, else a plain UDP socket) and the
    # stream buffers, which become resident once a frame filled them (anonymous)
    expected = BASE_MIB + len(LABELS) * RING_MIB + buffers
    print(
        f"  RSS {end['rss']} MiB at the end (anonymous {end['anon']}, file-backed {end['file']}; peak "
        f"{end['peak']}) against {BASE_MIB} MiB code and heap + {len(LABELS)} x {RING_MIB} MiB packet rings + "
        f"{STREAM_BUFFERS} stream buffers x {payload:.0f} MiB of frames = {expected:.0f} MiB"
    )
    rep.add(
        "memory.camera_service.rss",
        "camera-service RSS at full resolution",
        end["rss"],
        "MiB",
        5,
        f"{BASE_MIB}+4x{RING_MIB}+{STREAM_BUFFERS}x{payload:.0f} = {expected:.0f} MiB",
        end["rss"] / expected,
        note=f"anon {end['anon']:.0f} (buffers), file {end['file']:.0f} (rings, code)",
    )
    for name, keys in LEAN.items():
        lean = r.get(f"camera_{name}")
        if lean is None:
            continue
        lr, nb, ps = lean["rss"], keys["stream_buffers"], keys["packet_socket"]
        # without the packet socket there is no ring: the packets wait in a UDP socket's kernel buffer,
        # which is not this process's RSS
        ring = RING_MIB if ps else 0
        lean_expected = BASE_MIB + len(LABELS) * ring + nb * payload
        codes = ", ".join(f"{k} {v}" for k, v in lean["error_codes"].items()) or "none"
        print(
            f"  stream_buffers = {nb}, packet_socket = {str(ps).lower()}: {lean['frames']} of "
            f"{lean['captures'] * len(LABELS)} frames, errors: {codes}; RSS {lr['rss']} MiB (anonymous "
            f"{lr['anon']}, file-backed {lr['file']}) against {BASE_MIB} MiB + {len(LABELS)} x {ring} MiB rings + "
            f"{nb} x {payload:.0f} MiB = {lean_expected:.0f} MiB"
        )
        rep.add(
            f"memory.camera_service.rss_{name}",
            f"camera-service RSS, stream_buffers={nb}, packet_socket={str(ps).lower()}",
            lr["rss"],
            "MiB",
            5,
            f"{BASE_MIB}+4x{ring}+{nb}x{payload:.0f} = {lean_expected:.0f} MiB",
            lr["rss"] / lean_expected,
            note=f"{lean['frames']}/{lean['captures'] * len(LABELS)} frames whole, {lean['errors']} reported lost; "
            f"anon {lr['anon']:.0f}, file {lr['file']:.0f}",
        )
    for w in (1, 2):
        x = r[f"workers_{w}"]
        e, b, q = x["e2e"], x["bound"], x["ratio"]
        print(f"{w} encoder-worker(s), lossless effort 3, {e['n']} captures one at a time:")
        print(f"  trigger -> last CamEvent: {fmt_summary(e)}")
        print(f"  bound (slowest delivery + encode time / {w}): {fmt_summary(b)}; ratio {fmt_summary(q, '')}")
        for k, s in x["stages"].items():
            print(f"    {k:13} {fmt_summary(s)}")
        print(f"    encode+write by format: { {k: v['p50'] for k, v in x['encode_write_by_format'].items()} }")
        cl = x["ceiling"]
        print(
            f"  ceiling, zero-length moves: {cl['triggers_per_min']} triggers/min, {cl['stored_captures_per_min']} "
            f"captures stored/min over {cl['seconds']} s"
        )
        rep.add(
            f"pipeline.w{w}.e2e.p99",
            f"trigger -> last CamEvent p99, {w} worker(s)",
            e["p99"],
            "ms",
            3,
            f"bound p99 {b['p99']:.0f} ms",
            q["p99"] if q["p99"] == q["p99"] else None,
            "e2e/bound p99 <= 1.2",
            q["p99"] <= 1.2,
            f"p50 {e['p50']:.0f} ms; per-capture ratio p50 {q['p50']:.2f} p99 {q['p99']:.2f}",
        )
        if w > 1:
            sq = x["ratio_split"]
            rep.add(
                f"pipeline.w{w}.e2e_split.p99",
                "  e2e / bound of the broker's split of the frames, p99",
                sq["p99"],
                "",
                3,
                "slowest delivery + busiest worker",
                note=f"p50 {sq['p50']:.2f}: the frames go to the workers one by one (shared subscription), "
                "so one worker can get the two large ones",
            )
        for k in ("delivery", "queue", "encode_write", "announce"):
            s = x["stages"][k]
            rep.add(
                f"pipeline.w{w}.stage.{k}",
                f"  stage {k}, p50 (p99 in note)",
                s["p50"],
                "ms",
                3,
                note=f"p99 {s['p99']:.0f} ms",
            )
        if w == 1:
            er = x["encoder_rss"]
            print(f"  encoder-worker RSS after the full-resolution captures: {er['rss']} MiB (peak {er['peak']})")
            rep.add(
                "memory.encoder_worker.full_res_peak",
                "encoder-worker peak RSS, 2048x2048 frames",
                er["peak"],
                "MiB",
                5,
                "80 MiB",
                er["peak"] / 80.0,
                "<= 80 MiB",
                er["peak"] <= 80.0,
                f"RSS now {er['rss']:.0f} MiB; RGB8 frame 12 MiB",
            )
        rep.add(
            f"pipeline.w{w}.ceiling",
            f"  ceiling, captures stored/min, {w} worker(s)",
            cl["stored_captures_per_min"],
            "/min",
            3,
            f"{cl['triggers_per_min']:.0f} triggered/min",
            note="zero-length moves",
        )
    rep.detail("pipeline", r)


if __name__ == "__main__":
    main()
