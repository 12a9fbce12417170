"""`python -m recorder.cli`: read the event store — captures, events, gaps, rejected — replay and export it.

python -m recorder.cli --config config/sim.toml captures [--since -1h] [--json]
python -m recorder.cli events --type fgc.camera.trigger.v1 --since -10m --limit 20
python -m recorder.cli gaps
python -m recorder.cli replay --since -5m --speed 10 --to-rig replay1
python -m recorder.cli export-mcap run/last-hour.mcap --since -1h
"""

from __future__ import annotations

import json
import logging
import sqlite3
import sys
import tomllib
from datetime import UTC, datetime
from typing import Any, NoReturn

import typer

from fgc_common.config import BrokerSettings, ConfigError, load_config
from fgc_common.schemas import store as schema_store

from . import query
from .config import RecorderSettings

app = typer.Typer(
    help="fgc event store: captures, events, gaps, replay, MCAP export", no_args_is_help=True, add_completion=False
)

_state: dict[str, Any] = {}

SinceOpt = typer.Option(None, "--since", help="unix ms, ISO 8601, or relative: -90s, -10m, -2h, -1d")
UntilOpt = typer.Option(None, "--until", help="exclusive end; same forms as --since")
TypeOpt = typer.Option(None, "--type", "-t", help="event type, repeatable")
SourceOpt = typer.Option(None, "--source", help="fgc/<rig>/<service>")
JsonOpt = typer.Option(False, "--json", help="JSON instead of a table")


@app.callback()
def main(
    config: str | None = typer.Option(None, "--config", "-c", help="rig TOML (default $FGC_CONFIG or config/sim.toml)"),
    db: str | None = typer.Option(None, "--db", help="event database (default: db_path of the recorder table)"),
) -> None:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("paho").setLevel(logging.ERROR)
    _state.clear()  # one invocation's options; never carried into the next (tests call app() repeatedly)
    _state.update(config=config, db=db)


def _cfg():
    if "cfg" not in _state:
        try:
            _state["cfg"] = load_config("recorder", RecorderSettings, _state.get("config"))
        except ConfigError as exc:
            _fail(str(exc))
    return _state["cfg"]


def _replay_topics() -> list[str]:
    """Where the rig's broker lets the replay user publish: [mosquitto] replay_topics (the same default)."""
    from fgc_common.provision import MosquittoSettings

    path = _cfg().path
    try:
        with open(path, "rb") as f:
            has_table = "mosquitto" in tomllib.load(f)
        if not has_table:  # a config without [mosquitto]: its broker was provisioned with the defaults
            return MosquittoSettings().replay_topics
        return load_config("mosquitto", MosquittoSettings, path).service.replay_topics
    except ConfigError as exc:
        _fail(str(exc))


def _conn() -> sqlite3.Connection:
    path = _state.get("db") or _cfg().service.db_path
    try:
        return query.connect(path)
    except query.QueryError as exc:
        _fail(str(exc))


def _fail(message: str, code: int = 2) -> NoReturn:
    typer.echo(f"recorder: {message}", err=True)
    raise typer.Exit(code)


def _time(text: str | None) -> int | None:
    try:
        return query.parse_time(text)
    except query.QueryError as exc:
        _fail(str(exc))


def _iso(ms: int | None) -> str:
    if ms is None:
        return "-"
    try:
        return datetime.fromtimestamp(ms / 1000, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.") + f"{ms % 1000:03d}"
    except (OverflowError, ValueError, OSError):  # a unix_ms far outside the calendar: show it as it is
        return f"{ms} ms"


def _table(headers: list[str], rows: list[list[Any]]) -> None:
    cells = [[str(c) for c in r] for r in rows]
    widths = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(headers)]
    typer.echo("  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip())
    for r in cells:
        typer.echo("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


@app.command()
def captures(
    since: str | None = SinceOpt,
    until: str | None = UntilOpt,
    capture_id: str | None = typer.Option(None, "--id", help="one capture"),
    limit: int = typer.Option(50, "--limit", "-n", min=1, help="newest N captures"),
    as_json: bool = JsonOpt,
) -> None:
    """The capture catalog: trigger time, yaw/pitch, cameras, frames and stored files."""
    caps = query.captures(_conn(), since_ms=_time(since), until_ms=_time(until), capture_id=capture_id, limit=limit)
    if as_json:
        typer.echo(json.dumps([c.to_dict() for c in caps], indent=2))
        return
    _table(
        ["capture_id", "trigger (UTC)", "yaw", "pitch", "cameras", "frames", "files", "bytes", "complete"],
        [
            [
                c.capture_id,
                _iso(c.trigger_ms),
                _f(c.yaw_deg),
                _f(c.pitch_deg),
                ",".join(c.cameras) or "-",
                len(c.frames),
                len(c.files),
                c.total_bytes,
                "yes" if c.complete else "no",
            ]
            for c in caps
        ],
    )
    for c in caps if capture_id else []:
        for f in sorted(c.files.values(), key=lambda f: f.label):
            typer.echo(f"  {f.label}: {f.path} ({f.bytes} bytes, {f.width}x{f.height})")


@app.command()
def events(
    event_type: list[str] | None = TypeOpt,
    source: str | None = SourceOpt,
    since: str | None = SinceOpt,
    until: str | None = UntilOpt,
    capture_id: str | None = typer.Option(None, "--capture", help="events of one capture"),
    limit: int = typer.Option(100, "--limit", "-n", min=1, help="at most N (the newest with --newest)"),
    newest: bool = typer.Option(False, "--newest", help="newest first"),
    as_json: bool = JsonOpt,
) -> None:
    """Stored events matching every filter, in arrival order."""
    found = query.events(
        _conn(),
        types=event_type or None,
        source=source,
        since_ms=_time(since),
        until_ms=_time(until),
        capture_id=capture_id,
        limit=limit,
        newest_first=newest,
    )
    if as_json:
        for ev in found:  # one envelope a line, like mosquitto_sub
            typer.echo(ev.payload.decode("utf-8", "replace"))
        return
    _table(
        ["time (UTC)", "type", "source", "seq", "topic", "data"],
        [
            [_iso(e.time_ms), e.type, e.source, e.sequence, e.topic, _short(json.dumps(e.data, separators=(",", ":")))]
            for e in found
        ],
    )


def _short(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


@app.command()
def gaps(
    source: str | None = SourceOpt, limit: int = typer.Option(100, "--limit", "-n", min=1), as_json: bool = JsonOpt
) -> None:
    """Sequence gaps the recorder detected (events a source published that never arrived)."""
    found = query.gaps(_conn(), source=source, limit=limit)
    if as_json:
        typer.echo(json.dumps(found, indent=2))
        return
    _table(
        ["detected (UTC)", "source", "expected", "received", "missing"],
        [[_iso(g["detected_ms"]), g["source"], g["expected"], g["received"], g["missing"]] for g in found],
    )


@app.command()
def rejected(limit: int = typer.Option(50, "--limit", "-n", min=1), as_json: bool = JsonOpt) -> None:
    """Messages that failed validation, kept with the reason (the input's first bytes, its length and sha256)."""
    found = query.rejected(_conn(), limit=limit)
    for r in found:
        r["payload"] = r["payload"][:200].decode("utf-8", "replace")
    if as_json:
        typer.echo(json.dumps(found, indent=2))
        return
    _table(
        ["last (UTC)", "count", "topic", "bytes", "code", "reason"],
        [
            [_iso(r["last_ms"]), r["count"], r["topic"], r["payload_bytes"], r["code"], _short(r["reason"])]
            for r in found
        ],
    )


@app.command()
def replay(
    since: str | None = SinceOpt,
    until: str | None = UntilOpt,
    event_type: list[str] | None = TypeOpt,
    source: str | None = SourceOpt,
    speed: float = typer.Option(1.0, "--speed", min=0.0, help="1 = original pace, 10 = ten times, 0 = flat out"),
    to_rig: str | None = typer.Option(None, "--to-rig", help="publish under fgc/<to-rig>/..."),
    prefix: str = typer.Option("", "--prefix", help="prepend to every topic, e.g. replay/"),
    host: str | None = typer.Option(None, "--host", help="target broker (default [broker] host)"),
    port: int | None = typer.Option(None, "--port", help="target broker port (default [broker] port)"),
    into_live: bool = typer.Option(False, "--into-live", help="allow replaying onto the live rig's own topics"),
) -> None:
    """Re-publish a recorded range (original ids, so recorders see duplicates)."""
    from .replay import ReplayError
    from .replay import replay as run_replay

    cfg = _cfg()
    target = BrokerSettings(
        **{**cfg.broker.model_dump(), **({"host": host} if host else {}), **({"port": port} if port else {})}
    )
    same_broker = (target.host, target.port) == (cfg.broker.host, cfg.broker.port)
    if same_broker and (to_rig in (None, cfg.rig.name)) and not prefix and not into_live:
        _fail(
            "this would replay onto the live rig's topics (services would act on old commands); "
            "give --to-rig, --prefix, another --host/--port, or --into-live"
        )
    # on the rig's own broker its ACL is known ([mosquitto] replay_topics); another broker's is its own
    allowed = _replay_topics() if same_broker else None
    try:
        result = run_replay(
            _conn(),
            target,
            allowed_topics=allowed,
            from_rig=cfg.rig.name,
            to_rig=to_rig,
            prefix=prefix,
            speed=speed,
            types=event_type or None,
            source=source,
            since_ms=_time(since),
            until_ms=_time(until),
        )
    except ReplayError as exc:
        _fail(str(exc))
    typer.echo(
        f"replayed {result.published} events ({result.acknowledged} acknowledged) to {target.host}:{target.port}"
    )
    if result.acknowledged < result.published:
        raise typer.Exit(1)


@app.command()
def verify(
    output_dir: str | None = typer.Option(None, "--output-dir", help="default: output_dir of the recorder table"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print only the problems and the summary"),
) -> None:
    """Check every catalogued image against its CamEvent's sha256; exit 1 if any is missing or altered."""
    from .verify import verify as run_verify

    root = output_dir or _cfg().service.output_dir
    counts: dict[str, int] = {}
    for f in run_verify(_conn(), root):
        counts[f.problem] = counts.get(f.problem, 0) + 1
        if f.problem != "ok" or not quiet:
            typer.echo(f"{f.problem:9s} {f.path}" + (f"  {f.detail}" if f.detail else ""))
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "no files in the catalog"
    typer.echo(f"verified under {root}: {summary}")
    if counts.get("missing") or counts.get("altered"):
        raise typer.Exit(1)


@app.command("export-mcap")
def export_mcap(
    out: str = typer.Argument(..., help="the .mcap file to write"),
    since: str | None = SinceOpt,
    until: str | None = UntilOpt,
    event_type: list[str] | None = TypeOpt,
    source: str | None = SourceOpt,
    compression: str = typer.Option("zstd", "--compression", help="zstd, lz4 or none"),
) -> None:
    """Write a range to MCAP, one JSON-schema channel per event type (opens in Foxglove)."""
    from .mcap_export import export

    if compression not in ("zstd", "lz4", "none"):
        _fail(f"unknown compression {compression!r} (zstd, lz4, none)")
    result = export(
        _conn(),
        out,
        schema_store(),
        types=event_type or None,
        source=source,
        since_ms=_time(since),
        until_ms=_time(until),
        compression=compression,
    )
    typer.echo(f"wrote {result.messages} events on {len(result.channels)} channels to {out}")


if __name__ == "__main__":
    sys.exit(app())
