"""The live path for real: a rig's Mosquitto bridged to the site's over TLS (the block fgc_common.provision
writes), each channel at its QoS, control requests in, and the central ACL keeping each rig to its own."""

from __future__ import annotations

import json

import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType
from fgc_common.site_registry import SITE_OPERATOR, SITE_VIEWER, render_bridge
from tests.harness.broker import Broker
from tests.harness.bus_probe import Probe
from tests.harness.wait import wait_until

pytestmark = pytest.mark.integration


def central(site, user: str, password: str, topic: str = "fgc/#") -> Probe:
    """A client of the site's central broker over TLS as one of its users, recording what it receives."""
    ca = str(site.settings.path("tls", "ca.crt"))
    return Probe("localhost", site.broker.tls_port, topic, client_id=user, username=user, password=password, tls_ca=ca)


def on(p: Probe, topic: str) -> list:
    return [m for m in list(p.messages) if m.topic == topic]


def env(type_: str, data: dict, rig: str) -> bytes:
    return json.dumps(make_envelope(f"fgc/{rig}/test", type_, data, 1)).encode()


STORED = {"capture_id": "c1", "label": "cam0", "path": "cam0/1.jxl", "unix_ms": 1, "yaw_deg": 0.0, "pitch_deg": 0.0,
          "width": 1, "height": 1, "bytes": 1, "encode_ms": 1.0}  # fmt: skip


def test_the_bridge_carries_each_channel_at_its_qos_and_control_requests_in(site, tmp_path):
    rig = "rigL"
    bundle = site.add_rig(rig)
    block = render_bridge(rig, "localhost", site.broker.tls_port, "", bundle.read("bridge.password"),
                          str(bundle.file("ca.crt")))  # fmt: skip
    rig_broker = Broker(tmp_path / "rig-mosquitto", conf_edit=lambda conf: conf + "\n" + block).start()
    users = site.broker.users()
    viewer = central(site, SITE_VIEWER, users[SITE_VIEWER])
    operator = central(site, SITE_OPERATOR, users[SITE_OPERATOR], topic=f"fgc/{rig}/control/result")
    local = Probe(rig_broker.host, rig_broker.port, client_id="fgc-test-rig-side")
    try:
        stored_topic = f"fgc/{rig}/image/cam0/stored"
        telemetry = f"fgc/{rig}/motor/telemetry"
        axis = {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 0, "standstill": True, "fault": False}

        def sent() -> bool:  # the bridge connects in the background: publish until the site sees one
            local.send_raw(stored_topic, env(EventType.IMAGE_STORED, STORED, rig), qos=1)
            local.send_raw(telemetry, env(EventType.MOTOR_TELEMETRY, {"yaw": axis, "unix_ms": 1}, rig), qos=0)
            return bool(on(viewer, stored_topic)) and bool(on(viewer, telemetry))

        wait_until(sent, 60, "the rig's events at the central broker", interval=1.0)
        assert {m.qos for m in on(viewer, stored_topic)} == {1}
        assert {m.qos for m in on(viewer, telemetry)} == {0}  # the telemetry line bridges at QoS 0

        control = f"fgc/{rig}/control/set"
        request = env(EventType.CONTROL_SET, {"active": False, "correlation_id": "from-site"}, rig)
        operator.send_raw(control, request, qos=1)
        local.wait_for(
            lambda msgs: any(m.topic == control for m in msgs), timeout=20, what="the site's control request at the rig"
        )
    finally:
        local.close()
        viewer.close()
        operator.close()
        rig_broker.stop()


def test_the_central_acl_keeps_each_bridge_user_to_its_own_rig(site):
    site.add_rig("rigM")
    site.add_rig("rigN")
    users = site.broker.users()
    viewer = central(site, SITE_VIEWER, users[SITE_VIEWER])
    m = central(site, "bridge_rigM", users["bridge_rigM"], topic="fgc/#")
    try:
        m.send_raw("fgc/rigN/error", b"forged", qos=1)  # another rig's channel
        m.send_raw("fgc/rigM/control/set", b"forged", qos=1)  # only in, never out
        error = {"service": "x", "code": "handler.exception", "message": "m"}
        m.send_raw("fgc/rigM/error", env(EventType.ERROR, error, "rigM"), qos=1)
        wait_until(lambda: on(viewer, "fgc/rigM/error"), 20, "rigM's own channel at the site")
        assert not on(viewer, "fgc/rigN/error") and not on(viewer, "fgc/rigM/control/set")
        assert not on(m, "fgc/rigN/error")  # and it reads nothing but its own control requests
    finally:
        m.close()
        viewer.close()
