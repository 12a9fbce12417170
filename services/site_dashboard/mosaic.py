"""Pure: each rig's scan grid as a mosaic — the catalog's latest image per (grid index, camera) laid out
as rows of pitch (highest first) × columns of yaw, the way the rig dashboard's coverage page draws it."""

from __future__ import annotations

from typing import Any

__pure__ = True  # no I/O; strict mypy (tests/harness/purity.py)


def mosaic(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """rows: {grid_index, yaw_deg, pitch_deg, label, capture_id, unix_ms, thumb} (one a grid index and camera)."""
    where: dict[int, tuple[float, float]] = {}
    shots: dict[int, dict[str, dict[str, Any]]] = {}
    for r in rows:
        i = int(r["grid_index"])
        where.setdefault(i, (round(float(r["yaw_deg"] or 0.0), 1), round(float(r["pitch_deg"] or 0.0), 1)))
        shots.setdefault(i, {})[str(r["label"])] = {
            "capture_id": r["capture_id"],
            "unix_ms": r["unix_ms"],
            "thumb": bool(r["thumb"]),
        }
    yaws = sorted({y for y, _ in where.values()})
    pitches = sorted({p for _, p in where.values()}, reverse=True)
    # the lowest index wins a position two waypoints share
    at: dict[tuple[float, float], int] = {pos: i for i, pos in sorted(where.items(), reverse=True)}
    grid = []
    for p in pitches:
        cells = []
        for y in yaws:
            cell_index: int | None = at.get((y, p))
            cells.append(
                {
                    "grid_index": cell_index,
                    "yaw_deg": y,
                    "pitch_deg": p,
                    "images": dict(sorted(shots.get(cell_index, {}).items())) if cell_index is not None else {},
                }
            )
        grid.append({"pitch_deg": p, "cells": cells})
    labels = sorted({str(r["label"]) for r in rows})
    return {"yaws": yaws, "pitches": pitches, "rows": grid, "labels": labels, "waypoints": len(where)}


def mosaics(by_rig: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    return [{"rig": rig, **mosaic(rows)} for rig, rows in sorted(by_rig.items())]
