"""Benchmark: the encoder-worker's encode path vs a bare imagecodecs.jpegxl_encode call (prints, asserts nothing).

Same 2448x2048 Mono8 frame and settings on both sides, effort 1/3/7, lossless and lossy (distance 1):
  direct  = imagecodecs.jpegxl_encode(frame)                                (no rotation, no thumbnail)
  encode  = encoder_worker.encode.encode_frame (rotate 90° CCW + JPEG XL + JPEG thumbnail)
  worker  = spool.parse + encode_frame + two durable atomic writes (what one frame costs the worker,
            minus MQTT)
Ratio = path throughput / direct throughput (1.0 = no overhead).
Run: .venv/bin/python benchmarks/encoder_bench.py [--threads N] [--min-seconds S]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time

import imagecodecs
import numpy as np

from encoder_worker import spool
from encoder_worker.encode import EncoderSettings, encode_frame
from encoder_worker.files import atomic_write, output_paths

W, H = 2448, 2048


def scene(seed: int = 0) -> np.ndarray:
    """A camera-like frame: smooth shading, some edges, sensor noise (pure noise would not compress)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = 90 + 60 * np.sin(x / 150.0) * np.cos(y / 110.0) + 40 * ((x // 200 + y // 200) % 2)
    img += rng.normal(0, 3.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def timed(fn, min_seconds: float, min_reps: int = 3) -> float:
    """Seconds per call (best of the runs, after one warm-up)."""
    fn()
    best, total, reps = float("inf"), 0.0, 0
    while reps < min_reps or total < min_seconds:
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        best, total, reps = min(best, dt), total + dt, reps + 1
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--min-seconds", type=float, default=2.0)
    args = ap.parse_args()
    img = scene()
    header = spool.make_header("bench", "cam0", img, "Mono8")
    blob = spool.serialize(header, spool.pixel_bytes(img, "Mono8"))
    mp = W * H / 1e6
    print(
        f"{imagecodecs.jpegxl_version()}, imagecodecs {imagecodecs.__version__}, numpy {np.__version__}, "
        f"{platform.processor() or platform.machine()}, threads={args.threads}, frame {W}x{H} Mono8 ({mp:.1f} MP)"
    )
    print(
        f"{'mode':>8} {'effort':>6} {'bytes':>9} {'direct fps':>10} {'encode fps':>10} {'ratio':>6} {'worker fps':>10} "
        f"{'ratio':>6} {'MP/s':>6}"
    )
    with tempfile.TemporaryDirectory() as out:
        for lossless, effort in [(True, 1), (True, 3), (True, 7), (False, 1), (False, 3), (False, 7)]:
            settings = EncoderSettings(
                lossless=lossless, effort=effort, distance=1.0, threads=args.threads, thumbnail_px=256
            )
            params = settings.jxl_params("Mono8")
            size = len(imagecodecs.jpegxl_encode(img, **params))

            def worker_path() -> None:
                frame = spool.parse(blob, "bench.cam0.frame")
                enc = encode_frame(frame, settings)
                jxl, thumb = output_paths(out, "cam0", header["unix_ms"])
                atomic_write(jxl, enc.jxl)
                atomic_write(thumb, enc.thumbnail)

            direct = timed(lambda: imagecodecs.jpegxl_encode(img, **params), args.min_seconds)
            encode = timed(
                lambda: encode_frame(spool.SpoolFrame(header, blob[-img.size :]), settings), args.min_seconds
            )
            worker = timed(worker_path, args.min_seconds)
            print(
                f"{'lossless' if lossless else 'd=1.0':>8} {effort:>6} {size:>9} {1 / direct:>10.2f} {1 / encode:>10.2f} {direct / encode:>6.2f} "
                f"{1 / worker:>10.2f} {direct / worker:>6.2f} {mp / worker:>6.1f}"
            )


if __name__ == "__main__":
    main()
