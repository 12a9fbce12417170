"""Rig config files for tests, benchmarks and make targets: config/sim.toml as a dict, tables deep-merged
over it, and a small TOML writer for the result."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
SIM_CONFIG = REPO / "config" / "sim.toml"


def load_sim() -> dict[str, Any]:
    """config/sim.toml, parsed."""
    with open(SIM_CONFIG, "rb") as f:
        return tomllib.load(f)


def deep_merge(base: dict, override: dict) -> dict:
    """base with override laid over it: tables merged key by key, every other value replaced."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def dump_toml(data: dict[str, Any]) -> str:
    """A small TOML writer for test configs (tables, arrays of tables, scalars, lists of scalars)."""

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} to TOML")

    lines: list[str] = []

    def key(k: str) -> str:  # a key with dots (an event type) must be quoted, or TOML nests it
        return k if all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)

    def table(prefix: str, d: dict) -> None:
        plain = {
            k: v
            for k, v in d.items()
            if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))
        }
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{key(k)} = {scalar(v)}" for k, v in plain.items())
        lines.append("")
        for k, v in d.items():
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                table(name, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{name}]]")
                    lines.extend(f"{ik} = {scalar(iv)}" for ik, iv in item.items())
                    lines.append("")

    table("", data)
    return "\n".join(lines)
