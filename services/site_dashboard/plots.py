"""Pure: small SVG plots rendered on the server (bars a bucket, or a line), numbers only — nothing of an
event's text reaches the markup, so there is nothing to escape."""

from __future__ import annotations

from collections.abc import Sequence

__pure__ = True  # no I/O; strict mypy (tests/harness/purity.py)

W, H = 600, 120


def bars(values: Sequence[int | float], *, label: str, css: str = "bar") -> str:
    n = max(1, len(values))
    top = max([1.0, *(float(v) for v in values)])
    bw = W / n
    rects = []
    for i, v in enumerate(values):
        if not v:
            continue
        h = float(v) / top * (H - 14)
        rects.append(
            f'<rect class="{css}" x="{i * bw:.1f}" y="{H - h:.1f}" width="{max(1.0, bw - 1):.1f}" '
            f'height="{h:.1f}"><title>{float(v):g}</title></rect>'
        )
    return _svg(label, top, "".join(rects))


def line(points: Sequence[tuple[int, float | None]], buckets: int, *, label: str, css: str = "line") -> str:
    """points: (bucket index, value); None values break the line."""
    vals = [v for _, v in points if v is not None]
    top = max([1.0, *vals])
    n = max(1, buckets - 1)
    segs: list[list[str]] = [[]]
    for i, v in points:
        if v is None:
            segs.append([])
            continue
        segs[-1].append(f"{i / n * W:.1f},{H - v / top * (H - 14):.1f}")
    body = "".join(f'<polyline class="{css}" points="{" ".join(s)}"/>' for s in segs if s)
    return _svg(label, top, body)


def _svg(label: str, top: float, body: str) -> str:
    safe = "".join(ch for ch in label if ch.isalnum() or ch in " /,.-()")  # labels are ours; kept plain anyway
    return (
        f'<svg class="plot" viewBox="0 0 {W} {H}" preserveAspectRatio="none" role="img" aria-label="{safe}">'
        f'<line class="axis" x1="0" y1="{H}" x2="{W}" y2="{H}"/>{body}'
        f'<text class="peak" x="4" y="11">max {top:g}</text></svg>'
    )
