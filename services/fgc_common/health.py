"""`python -m fgc_common.health <file> [--max-age 15]`: exit 0 if the heartbeat file is fresh, else 1.

The file is the one a service touches while its bus is connected and its main loop beats
($FGC_HEARTBEAT_FILE, fgc_common.liveness): a container health check needs nothing but this.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

DEFAULT_MAX_AGE_S = 15.0


def heartbeat_age(path: Path, now: float | None = None) -> float:
    """Seconds since the file was last touched; FileNotFoundError when it is missing."""
    return (time.time() if now is None else now) - path.stat().st_mtime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fgc_common.health", description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path, help="the heartbeat file ($FGC_HEARTBEAT_FILE of the service)")
    parser.add_argument("--max-age", type=float, default=DEFAULT_MAX_AGE_S, help="seconds (default %(default)s)")
    args = parser.parse_args(argv)
    try:
        age = heartbeat_age(args.file)
    except OSError as exc:
        print(f"unhealthy: {args.file}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    if age > args.max_age:
        print(f"unhealthy: {args.file} last touched {age:.1f} s ago (max {args.max_age:g} s)", file=sys.stderr)
        return 1
    print(f"healthy: {args.file} touched {max(age, 0.0):.1f} s ago")
    return 0


if __name__ == "__main__":
    sys.exit(main())
