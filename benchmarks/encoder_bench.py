"""Benchmark, target 1: the encoder-worker's whole path per frame against a direct libjxl call.

Same 2448x2048 frame (the rig's sensor), same settings and threads on both sides:
  direct  imagecodecs.jpegxl_encode(frame)                        (libjxl alone, no rotation)
  path    what the worker does per frame, with the worker's own functions and its three stages: claim
          and map the spool file (tmpfs; written rotated, as the camera-service does, or as delivered
          with --as-delivered), parse, encode_frame (JPEG XL, thumbnail; the rotation only for an
          as-delivered file) with the pixels hashed on another thread meanwhile (encode_hashing), close
          the mapping; then on the writer stage the outbox's durable writes (disk); then on the
          announcer stage the stored event published to a real Mosquitto, its PUBACK awaited, the spool
          file deleted. Each stage holds one frame, as in the worker, so one repetition is a batch of
          frames (6 at effort-1 speeds, else 3); its rate is the interval between frames leaving it
          (first deleted to last, as the service row takes the process's), its batch time per frame
          holds the pipeline's fill and drain as well
  service the real encoder-worker process fed frames through the spool and frame events (a few modes)
  disk    this disk's durable write of the same bytes (one frame's .jxl, thumbnail and sidecar as one new
          file: write, fsync, directory fsync), the floor of any store that survives a power cut
The target's bound is the slower of the two stages a pipelined worker cannot avoid: bound time =
max(direct, disk) per frame, i.e. min(libjxl rate, durable-write rate); ratio = bound time / the path's
interval (1.0 = the path is at its bound), beside the batch's and the ratio against libjxl alone. The sides run interleaved and
each keeps its best time, so a load change hits all alike. Lossless effort 1/3/7 and lossy distance 1
effort 1/3/7 on Mono8; Mono16 and RGB8 at effort 1 and 3.

usage: .venv/bin/python benchmarks/encoder_bench.py [--threads 2] [--min-seconds 1.5] [--as-delivered]
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import imagecodecs
import numpy as np
from _report import Report, suite_args
from _rig import BenchClient, Broker, Stack, bus_settings, encoder_user, remove, rig_config, workdir
from _stats import best_of

from encoder_worker import spool
from encoder_worker.encode import EncoderSettings, encode_hashing, stored_event
from encoder_worker.files import Claim, fsync_dir
from encoder_worker.imaging import rotate_ccw, thumbnail
from encoder_worker.outbox import Slot, nothing_stored_at, store_frame, write_new
from encoder_worker.stage import Stage
from fgc_common.bus import Bus
from fgc_common.registry import EventType

W, H = 2448, 2048
MONO8 = [(True, 1), (True, 3), (True, 7), (False, 1), (False, 3), (False, 7)]
OTHERS = [(True, 1), (True, 3), (False, 3)]
MODES = [("Mono8", ll, e) for ll, e in MONO8] + [(f, ll, e) for f in ("Mono16", "RGB8") for ll, e in OTHERS]
SERVICE_MODES = [("Mono8", True, 1), ("Mono8", True, 3)]
STAGES = ("map", "parse", "lookup", "encode_frame", "store", "announce", "delete")
SIDECAR_BYTES = 1_500  # a CamEvent sidecar, about
FAST_DIRECT_S = 0.1  # below this libjxl time a batch is 6 frames, above it 3 (the writes are then ~1-5 %)


def scene(fmt: str, seed: int = 0) -> np.ndarray:
    """A camera-like frame: smooth shading, edges, sensor noise (pure noise would not compress)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = 90 + 60 * np.sin(x / 150.0) * np.cos(y / 110.0) + 40 * ((x // 200 + y // 200) % 2)
    img += rng.normal(0, 3.0, img.shape)
    if fmt == "Mono16":
        return np.clip(img * 256, 0, 65535).astype(np.uint16)
    mono = np.clip(img, 0, 255).astype(np.uint8)
    if fmt == "RGB8":
        return np.ascontiguousarray(np.stack([mono, np.roll(mono, 40, axis=1), mono[::-1]], axis=-1))
    return mono


class WorkerPath:
    """Frames through the worker's two stages, each step timed; the spool files are written untimed beforehand."""

    def __init__(
        self,
        img: np.ndarray,
        fmt: str,
        settings: EncoderSettings,
        spool_dir: Path,
        out: Path,
        bus: Bus,
        batch: int,
        as_delivered: bool = False,
    ):
        self.img, self.fmt, self.settings = img, fmt, settings
        self.spool_dir, self.out, self.bus, self.batch = spool_dir, out, bus, batch
        # as the camera-service writes it: rotated already (spool version 2), or as delivered (version 1,
        # the worker rotates) with --as-delivered
        self.fields = {} if as_delivered else {"orientation": spool.ROT90CCW}
        self.pixels = spool.pixel_bytes(img if as_delivered else rotate_ccw(img), fmt)
        self.n = 0
        self.stages: dict[str, list[float]] = {s: [] for s in STAGES}
        self.done_at: list[float] = []  # when each frame of the running batch was announced and deleted
        self.intervals: list[float] = []  # per batch: (last done - first done) / (frames - 1)
        self.writer: Stage[tuple] = Stage(self._write, name="bench-writer")
        self.announcer: Stage[tuple] = Stage(self._announce, name="bench-announcer")
        self.announcer.start()
        self.writer.start()
        self.hasher = ThreadPoolExecutor(max_workers=1)

    def close(self) -> None:
        self.writer.close(30)
        self.announcer.close(30)
        self.hasher.shutdown()

    def prepare(self) -> list[Path]:
        paths = []
        for _ in range(self.batch):
            self.n += 1
            header = spool.make_header(
                f"bench-{self.n}", "cam0", self.img, self.fmt, unix_ms=1_800_000_000_000 + self.n, **self.fields
            )
            paths.append(spool.write(self.spool_dir, header, self.pixels))
        return paths

    def __call__(self, paths: list[Path]) -> None:
        self.done_at.clear()
        for path in paths:
            self._encode(path)
        self.writer.wait_idle()
        self.announcer.wait_idle()
        # the pipeline's rate: one frame out every interval once it is full, as the real worker process's
        # row takes it (first stored event to last); the per-batch time holds the fill and drain as well
        if len(self.done_at) >= 2:
            self.intervals.append((self.done_at[-1] - self.done_at[0]) / (len(self.done_at) - 1))

    def _encode(self, path: Path) -> None:
        t = [time.perf_counter()]
        claim = Claim.take(path)
        assert claim is not None
        with claim.mapped() as data:
            t.append(time.perf_counter())
            frame = spool.parse(data, path.name)
            t.append(time.perf_counter())
            assert nothing_stored_at(self.out, frame.label, frame.header["unix_ms"])
            t.append(time.perf_counter())
            enc, source_sha = encode_hashing(frame, self.settings, self.hasher)  # as the worker: hash meanwhile
            t.append(time.perf_counter())
            header_only = frame.header_only()
            del frame
        for name, a, b in zip(STAGES, t, t[1:]):
            self.stages[name].append(b - a)
        self.writer.submit((claim, header_only, enc, source_sha))  # waits while the previous frame is written

    def _write(self, job: tuple) -> None:
        # the worker's outbox, as in EncoderWorker: .jxl, thumbnail and the sidecar linked into place
        # (never replacing a file), one directory sync for the three
        claim, frame, enc, source_sha = job
        t = [time.perf_counter()]

        def build(slot: Slot, jxl_sha: str) -> dict:
            data = stored_event(frame, enc, str(slot.jxl), str(slot.thumb) if enc.thumbnail is not None else None)
            data.update(sha256=jxl_sha, source_sha256=source_sha, sidecar=str(slot.sidecar))
            return self.bus.envelope(EventType.IMAGE_STORED, data)

        label, unix_ms = frame.label, frame.header["unix_ms"]
        stored = store_frame(self.out, label, unix_ms, frame.capture_id, source_sha, enc.jxl, enc.thumbnail, build)
        self.stages["store"].append(time.perf_counter() - t[0])
        self.announcer.submit((claim, label, stored))  # waits while the previous frame is announced

    def _announce(self, job: tuple) -> None:
        # as the worker's announcer stage: the stored event, its PUBACK awaited, then the spool file deleted
        claim, label, stored = job
        t = [time.perf_counter()]
        topic = self.bus.topic(EventType.IMAGE_STORED, label=label)
        info = self.bus.publish_raw(topic, stored.payload, qos=1, wait_s=10)
        assert info.is_published()
        t.append(time.perf_counter())
        claim.delete()
        claim.release()
        t.append(time.perf_counter())
        self.done_at.append(t[-1])
        for name, a, b in zip(STAGES[5:], t, t[1:]):
            self.stages[name].append(b - a)
        for path_ in (stored.slot.jxl, stored.slot.thumb, stored.slot.sidecar):
            path_.unlink(missing_ok=True)


def service_throughput(
    work: Path,
    broker: Broker,
    img: np.ndarray,
    fmt: str,
    lossless: bool,
    effort: int,
    threads: int,
    frames: int,
    as_delivered: bool = False,
) -> float:
    """Frames/s of the real encoder-worker process. The frames are in the spool before it starts (it
    encodes whatever the spool holds at start), so nothing else competes for the cores meanwhile; the rate
    is taken from its first stored event to its last, the steady state without the process's start."""
    sub = work / f"svc-{fmt}-{effort}"
    config = rig_config(sub, broker, encoder_worker={"lossless": lossless, "effort": effort, "threads": threads})
    spool_dir = sub / "run" / "spool"
    fields = {} if as_delivered else {"orientation": spool.ROT90CCW}
    pixels = spool.pixel_bytes(img if as_delivered else rotate_ccw(img), fmt)
    for i in range(frames):
        header = spool.make_header(f"svc-{effort}-{i}", "cam0", img, fmt, unix_ms=1_800_000_100_000 + i, **fields)
        spool.write(spool_dir, header, pixels)
    stack = Stack(config, sub / "logs")
    bus = BenchClient(broker, client_id=f"bench-enc-{effort}")
    try:
        stack.start("encoder_worker")
        bus.wait(lambda: len(bus.by_type.get("fgc.image.stored.v1", [])) >= frames, 60 + frames * 10, "stored")
        stored = bus.of("fgc.image.stored.v1")
        return (frames - 1) / (stored[-1].at - stored[0].at)
    finally:
        bus.close()
        stack.stop_all()


def _write_each_synced(path: Path, data: bytes) -> None:
    """The write as it was before the outbox: temp, fsync, rename, and a directory sync per file."""
    tmp = path.with_name(f".{path.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    fsync_dir(path.parent)


def disk_writer(out: Path, jxl_bytes: int, thumb_bytes: int, sidecar_bytes: int, batch: int):
    """(setup, fn) for best_of: `batch` frames' bytes written durably, each frame as one new file (write,
    fsync) and one directory fsync a frame: the least any durable store of those bytes costs on this disk."""
    out.mkdir(parents=True, exist_ok=True)
    blob = os.urandom(jxl_bytes + thumb_bytes + sidecar_bytes)
    names = [out / f"disk-{i}.bin" for i in range(batch)]

    def setup() -> None:
        for name in names:
            name.unlink(missing_ok=True)

    def run(_: None) -> None:
        for name in names:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            try:
                view = memoryview(blob)
                while view:
                    view = view[os.write(fd, view) :]
                os.fsync(fd)
            finally:
                os.close(fd)
            fsync_dir(out)

    return setup, run


def write_policies(out: Path, jxl_bytes: int, scale: float) -> dict[str, float]:
    """The outbox's durable writes of one frame (.jxl, thumbnail, sidecar: fsync and link each, one
    directory sync for the three) against the earlier two writes with a directory sync each."""
    out.mkdir(parents=True, exist_ok=True)
    jxl, thumb, sidecar = os.urandom(jxl_bytes), os.urandom(20_000), os.urandom(1_500)

    def before() -> None:
        _write_each_synced(out / "a.jxl", jxl)
        _write_each_synced(out / "a.thumb.jpg", thumb)

    def as_now() -> None:
        names = (out / "b.jxl", out / "b.thumb.jpg", out / "b.json")
        for name in names:
            name.unlink(missing_ok=True)  # the outbox never replaces a file
        for name, data in zip(names, (jxl, thumb, sidecar)):
            write_new(name, data)
        fsync_dir(out)

    t = best_of({"before": before, "as_now": as_now}, 1.0 * scale, 10)
    return {f"{k}_ms": round(min(v["wall"]) * 1000, 2) for k, v in t.items()} | {
        f"{k}_p50_ms": round(sorted(v["wall"])[len(v["wall"]) // 2] * 1000, 2) for k, v in t.items()
    }


def encoder_stage_ab(fmt: str, threads: int, scale: float) -> dict[str, float]:
    """The encoder stage alone (encode_hashing: libjxl, the thumbnail and the hash beside it) on the same
    frame spooled as delivered (version 1: the worker rotates) and rotated (version 2, as the
    camera-service writes it), against libjxl alone; interleaved in this process, best wall and CPU
    time of each. CPU time moves far less than wall time with other jobs on the machine."""
    img = scene(fmt)
    settings = EncoderSettings(lossless=True, effort=1, threads=threads)
    params = settings.jxl_params(fmt)
    as_delivered = spool.parse(spool.serialize(spool.make_header("ab", "cam0", img, fmt), spool.pixel_bytes(img, fmt)))
    rotated = spool.parse(spool.serialize(*spool.rotated_file("ab", "cam0", img, fmt)))
    with ThreadPoolExecutor(max_workers=1) as hasher:
        t = best_of(
            {
                "libjxl": lambda: imagecodecs.jpegxl_encode(img, **params),
                "as_delivered": lambda: encode_hashing(as_delivered, settings, hasher),
                "rotated": lambda: encode_hashing(rotated, settings, hasher),
            },
            min_seconds=1.0 * scale,
            min_reps=8,
        )
    best = {k: (min(v["wall"]), min(v["cpu"])) for k, v in t.items()}
    lib_wall, lib_cpu = best["libjxl"]
    out = {"libjxl_ms": round(lib_wall * 1000, 2), "libjxl_cpu_ms": round(lib_cpu * 1000, 2)}
    for k in ("as_delivered", "rotated"):
        out[f"{k}_ms"] = round(best[k][0] * 1000, 2)
        out[f"{k}_wall_ratio"] = round(lib_wall / best[k][0], 3)
        out[f"{k}_cpu_ratio"] = round(lib_cpu / best[k][1], 3)
    return out


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--min-seconds", type=float, default=1.5)
    ap.add_argument(
        "--as-delivered", action="store_true", help="spool files as delivered (version 1): the worker rotates"
    )
    args = ap.parse_args()
    rep = Report("encoder")
    work = workdir("encoder")  # on disk: the durable writes go where data/ would be
    spool_dir = workdir("encoder-spool", shm=True)
    broker = Broker(work / "mosquitto").start()
    # the worker's role under an instance of its own: the broker makes the user the client id, so a
    # connection as encoder_worker_bench would take over (and lose) the real worker's session below
    bus = Bus(bus_settings(broker), "rig1", encoder_user(broker, "path"))
    bus.start(wait_s=10)
    print(
        f"{imagecodecs.jpegxl_version()}, imagecodecs {imagecodecs.__version__}, threads={args.threads}, "
        f"{W}x{H} frames, spool {spool_dir}, output {work}"
    )
    results = {}
    try:
        for fmt, lossless, effort in MODES:
            img = scene(fmt)
            settings = EncoderSettings(lossless=lossless, effort=effort, distance=1.0, threads=args.threads)
            params = settings.jxl_params(fmt)
            t0 = time.perf_counter()
            imagecodecs.jpegxl_encode(img, **params)
            batch = 6 if time.perf_counter() - t0 < FAST_DIRECT_S else 3
            path = WorkerPath(img, fmt, settings, spool_dir, work / "data", bus, batch, args.as_delivered)

            def direct_batch() -> None:
                for _ in range(batch):
                    imagecodecs.jpegxl_encode(img, **params)

            slow = effort >= 7 or (effort >= 3 and fmt == "RGB8")
            rotated = rotate_ccw(img)
            size = len(imagecodecs.jpegxl_encode(img, **params))
            thumb_bytes = len(imagecodecs.jpeg8_encode(thumbnail(rotated, fmt, 256), level=80))
            disk = disk_writer(work / "disk", size, thumb_bytes, SIDECAR_BYTES, batch)
            try:
                t = best_of(
                    {"direct": direct_batch, "disk": disk, "path": (path.prepare, path)},
                    min_seconds=args.min_seconds * args.scale,
                    min_reps=2 if slow else 3,
                )
            finally:
                path.close()
            direct, whole = min(t["direct"]["wall"]) / batch, min(t["path"]["wall"]) / batch
            disk_s = min(t["disk"]["wall"]) / batch
            bound = max(direct, disk_s)
            steady = min(path.intervals[1:])  # [0] is best_of's untimed warm-up
            cpu_ratio = min(t["direct"]["cpu"]) / min(t["path"]["cpu"])
            rot = min(best_of({"r": lambda: rotate_ccw(img)}, 0.2, 5)["r"]["wall"])
            jpeg = lambda: imagecodecs.jpeg8_encode(thumbnail(rotated, fmt, 256), level=80)  # noqa: E731
            thumb = min(best_of({"t": jpeg}, 0.1, 5)["t"]["wall"])
            name = f"{fmt} {'lossless' if lossless else 'd=1'} e{effort}"
            key = f"encode.{fmt.lower()}.{'lossless' if lossless else 'd1'}.e{effort}"
            stages = {s: round(min(v) * 1000, 2) for s, v in path.stages.items()}
            encode = min(path.stages["encode_frame"])
            results[key] = {
                "direct_ms": round(direct * 1000, 1),
                "disk_ms": round(disk_s * 1000, 2),
                "bound_ms": round(bound * 1000, 1),
                "path_ms": round(whole * 1000, 1),
                "interval_ms": round(steady * 1000, 1),
                "bound_ratio": round(bound / steady, 3),
                "batch_bound_ratio": round(bound / whole, 3),
                "ratio": round(direct / whole, 3),
                "encode_frame_ratio": round(direct / encode, 3),
                "cpu_ratio": round(cpu_ratio, 3),
                "rotate_ms": round(rot * 1000, 2),
                "thumbnail_ms": round(thumb * 1000, 2),
                "stages_best_ms": stages,
                "bytes": size,
                "reps": len(t["direct"]["wall"]),
                "frames_per_rep": batch,
            }
            print(
                f"  {name:22} libjxl {direct * 1000:7.1f} ms  disk {disk_s * 1000:6.1f} ms  path every {steady * 1000:7.1f} ms"
                f" ({whole * 1000:.1f} ms a frame of a batch of {batch})  path/bound {bound / steady:.2f}"
                f" (batch {bound / whole:.2f})  path/libjxl {direct / steady:.2f}"
                f"  (encode_frame only {direct / encode:.2f}, CPU time {cpu_ratio:.2f}; rotate {rot * 1000:.1f}, "
                f"thumbnail {thumb * 1000:.1f}; best stages {stages})",
                flush=True,
            )
            which = "libjxl" if direct >= disk_s else "disk"
            rep.add(
                f"{key}.bound_ratio",
                f"encode {name}: path rate / min(libjxl, disk)",
                bound / steady,
                "",
                1,
                f"{which} {bound * 1000:.1f} ms",
                bound / steady,
                ">= 0.95",
                bound / steady >= 0.95,
                f"a frame every {steady * 1000:.1f} ms; libjxl {direct * 1000:.1f} ms, disk {disk_s * 1000:.1f} ms",
            )
            rep.add(
                f"{key}.batch_ratio",
                f"  one batch of {batch} frames, fill and drain in",
                bound / whole,
                "",
                1,
                f"{which} {bound * 1000:.1f} ms",
                bound / whole,
                "",
                None,
                f"{whole * 1000:.1f} ms a frame; path / libjxl alone {direct / whole:.2f}, CPU time {cpu_ratio:.2f}",
            )
        for fmt in ("Mono8", "Mono16", "RGB8"):
            ab = encoder_stage_ab(fmt, args.threads, args.scale)
            results[f"encode.{fmt.lower()}.lossless.e1"]["stage_ab"] = ab
            print(f"  encoder stage {fmt} lossless e1, spool as delivered vs rotated: {ab}", flush=True)
            rep.add(
                f"encode.{fmt.lower()}.lossless.e1.stage_cpu_ratio",
                f"  encoder stage CPU / libjxl, {fmt} e1, spool rotated",
                ab["rotated_cpu_ratio"],
                "",
                1,
                f"as delivered {ab['as_delivered_cpu_ratio']:.2f}",
                ab["rotated_cpu_ratio"] / ab["as_delivered_cpu_ratio"],
                note=f"wall: rotated {ab['rotated_wall_ratio']:.2f}, as delivered {ab['as_delivered_wall_ratio']:.2f}",
            )
        writes = write_policies(work / "data", results["encode.mono8.lossless.e1"]["bytes"], args.scale)
        results["writes"] = writes
        print(f"  the durable writes of one frame: {writes}")
        rep.add(
            "encode.writes.outbox",
            "  outbox writes (3 files, one dir sync) / before (2, each)",
            writes["as_now_ms"],
            "ms",
            None,
            f"before {writes['before_ms']:.1f} ms",
            writes["as_now_ms"] / writes["before_ms"],
        )
        for fmt, lossless, effort in SERVICE_MODES:
            img = scene(fmt)
            key = f"encode.{fmt.lower()}.{'lossless' if lossless else 'd1'}.e{effort}"
            frames = max(3, round((30 if effort == 1 else 8) * args.scale))
            fps = service_throughput(work, broker, img, fmt, lossless, effort, args.threads, frames, args.as_delivered)
            bound_ms = results[key]["bound_ms"]
            ratio = fps / (1000.0 / bound_ms)  # frames/s of the process over the bound's frames/s
            results[key]["service_fps"] = round(fps, 2)
            results[key]["service_bound_ratio"] = round(ratio, 3)
            print(f"  service {fmt} lossless e{effort}: {fps:.1f} frames/s = {ratio:.2f} x bound ({frames} frames)")
            rep.add(
                f"{key}.service_ratio",
                f"  the real worker process, {fmt} lossless e{effort}",
                ratio,
                "",
                1,
                f"bound {1000 / bound_ms:.1f} fps",
                ratio,
                ">= 0.95",
                ratio >= 0.95,
                f"{fps:.1f} frames/s; libjxl alone {1000 / results[key]['direct_ms']:.1f} fps",
            )
    finally:
        bus.stop()
        broker.stop()
        remove(work)
        remove(spool_dir)
    rep.detail("modes", results)
    rep.detail("threads", args.threads)
    rep.write(args.json)


if __name__ == "__main__":
    main()
