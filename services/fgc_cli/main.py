"""`fgc`: the operator's command line — send control requests and wait for their result, watch events.

fgc control point 135        # control code 1: yaw to heading 135, pitch held
fgc control scan             # control code 0: scan grid
fgc control pause | resume
fgc control interval 5
fgc control raw '{"control_code": 1, "target_hdg": 90}'
fgc watch                    # every event, one line each

A request is checked against fgc.control.set.v1 before anything is sent (no NaN, nothing out of range,
no field the schema does not name), so a typo is refused at once with the schema's message.
Exit codes of `fgc control`: 0 accepted, 1 rejected by the scheduler, 2 refused before sending (or a
bad config, no broker), 3 no answer from the scheduler in time.
"""

from __future__ import annotations

import json
import logging
import sys
import uuid
from collections.abc import Callable
from typing import Any

import typer

from fgc_common import control as control_api
from fgc_common.bus import Bus, BusOptions
from fgc_common.config import ConfigError, load_common
from fgc_common.registry import rig_root
from fgc_common.schemas import loads_strict

app = typer.Typer(help="fgc operator tools", no_args_is_help=True, add_completion=False)
control = typer.Typer(help="send fgc.control.set.v1 and wait for the scheduler's answer", no_args_is_help=True)
app.add_typer(control, name="control")

ConfigOpt = typer.Option(None, "--config", "-c", help="rig TOML (default $FGC_CONFIG or config/sim.toml)")
TimeoutOpt = typer.Option(5.0, "--timeout", help="seconds to wait for control/result")


def _bus(config: str | None, name: str = "operator") -> Bus:
    """A bus for a short-lived tool. `name` is the broker user ([broker] username overrides it): control
    requests go out as `operator`, `watch` reads as `viewer`; the password comes from
    <credentials_dir>/<user>.password (make credentials), so nobody types it (docs/security.md)."""
    # a tool's own messages say what went wrong; the bus's and paho's logs would only repeat it
    logging.getLogger("paho").setLevel(logging.CRITICAL)
    logging.getLogger("fgc.common").setLevel(logging.ERROR)
    try:
        cfg = load_common(config)
    except ConfigError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    client_id = f"fgc-{cfg.rig.name}-{name}-{uuid.uuid4().hex[:8]}"
    return Bus(cfg.broker, cfg.rig.name, name, options=BusOptions(announce=False, client_id=client_id))


EXIT_REJECTED, EXIT_REFUSED, EXIT_NO_ANSWER = 1, 2, 3


def _refuse(message: str) -> typer.Exit:
    typer.echo(f"refused before sending: {message}", err=True)
    return typer.Exit(EXIT_REFUSED)


def build(make: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    """A request from fgc_common.control's builders; a value out of the schema's bounds is refused here."""
    try:
        return make(*args)
    except control_api.RequestError as exc:
        raise _refuse(str(exc)) from None


def send_control(config: str | None, request: dict[str, Any], timeout: float) -> None:
    try:
        control_api.check(request)  # before connecting: a typo costs no broker round trip
    except control_api.RequestError as exc:
        raise _refuse(str(exc)) from None
    bus = _bus(config)
    client = control_api.ControlClient(bus, timeout, prefix="cli")
    bus.start(wait_s=timeout)
    if not bus.connected.is_set():
        who = bus.identity.username if bus.identity else "?"
        typer.echo(
            f"cannot reach the broker at {bus.broker.host}:{bus.broker.port} as {who}"
            " (is it running, and are the credentials in [broker] credentials_dir current?)",
            err=True,
        )
        bus.stop()
        raise typer.Exit(EXIT_REFUSED)
    try:
        answer = client.send(request)
    except control_api.ControlUnavailable as exc:
        typer.echo(f"{exc} (broker {bus.broker.host}:{bus.broker.port})", err=True)
        raise typer.Exit(EXIT_NO_ANSWER) from None
    finally:
        bus.stop()
    typer.echo(json.dumps(answer, indent=2))
    if not answer["accepted"]:
        raise typer.Exit(EXIT_REJECTED)


@control.command("scan")
def control_scan(config: str | None = ConfigOpt, timeout: float = TimeoutOpt):
    """Control code 0: ping-pong through the scan grid."""
    send_control(config, control_api.scan(), timeout)


@control.command("point")
def control_point(
    heading: float = typer.Argument(..., help="target heading in degrees, [0, 360)"),
    config: str | None = ConfigOpt,
    timeout: float = TimeoutOpt,
):
    """Control code 1: turn yaw to HEADING, pitch held."""
    send_control(config, build(control_api.point, heading), timeout)


@control.command("pause")
def control_pause(config: str | None = ConfigOpt, timeout: float = TimeoutOpt):
    """Stop capturing (the gimbal finishes its current move)."""
    send_control(config, control_api.pause(), timeout)


@control.command("resume")
def control_resume(config: str | None = ConfigOpt, timeout: float = TimeoutOpt):
    """Resume capturing."""
    send_control(config, control_api.resume(), timeout)


@control.command("interval")
def control_interval(
    seconds: float = typer.Argument(..., help="seconds between captures"),
    config: str | None = ConfigOpt,
    timeout: float = TimeoutOpt,
):
    """Set the capture interval."""
    send_control(config, build(control_api.interval, seconds), timeout)


@control.command("raw")
def control_raw(
    request: str = typer.Argument(..., help='JSON data, e.g. \'{"control_code": 1, "target_hdg": 90}\''),
    config: str | None = ConfigOpt,
    timeout: float = TimeoutOpt,
):
    """Send any control/set data (checked against the schema before sending)."""
    try:
        data = loads_strict(request)
    except ValueError as exc:
        typer.echo(f"refused before sending: not JSON: {exc}", err=True)
        raise typer.Exit(EXIT_REFUSED) from None
    if not isinstance(data, dict):
        typer.echo("refused before sending: the request must be a JSON object", err=True)
        raise typer.Exit(EXIT_REFUSED)
    send_control(config, data, timeout)


@app.command("watch")
def watch(config: str | None = ConfigOpt, topic: str = typer.Option("#", help="filter below fgc/<rig>/")):
    """Print every event as one line: time, type, source, data."""
    bus = _bus(config, "viewer")  # reading needs no more rights

    def show(msg) -> None:
        typer.echo(watch_line(msg.topic, bytes(msg.payload)))

    bus.subscribe_raw(f"{rig_root(bus.rig)}/{topic}", show)
    bus.start(wait_s=5)
    try:
        import time

        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        pass
    finally:
        bus.stop()


def watch_line(topic: str, payload: bytes) -> str:
    """One line for `fgc watch`, whatever the payload is (poison is shown, never raised)."""
    try:
        env = loads_strict(payload)
    except ValueError as exc:  # InvalidMessage too: too deep, not UTF-8, duplicate keys, huge numbers
        return f"(not usable JSON: {exc}) {topic} {payload[:200]!r}"
    if not isinstance(env, dict):
        return f"(not an envelope) {topic} {json.dumps(env)[:200]}"
    return f"{env.get('time')} {env.get('type')} {topic} {json.dumps(env.get('data'))[:2000]}"


def _mount_optional() -> None:
    """Mount service CLIs that exist (the recorder's catalog and replay tools)."""
    try:
        from recorder.cli import app as recorder_app
    except ImportError:
        return
    app.add_typer(recorder_app, name="recorder", help="the event store: captures, events, gaps, replay, export")


_mount_optional()

if __name__ == "__main__":
    sys.exit(app())
