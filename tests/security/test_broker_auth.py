"""Logging in to the real broker with the generated files: who gets in, and whose session is whose."""

from __future__ import annotations

import pytest

from fgc_common.bus import Bus, BusOptions
from recorder import query
from tests.harness.broker import Broker

from .helpers import NOT_AUTHORIZED, Client, envelope_bytes, login

pytestmark = pytest.mark.integration


def test_anonymous_and_wrong_passwords_are_refused(broker):
    anonymous = Client(broker.host, broker.port, client_id="anon").connect()
    assert not anonymous.accepted and anonymous.connack.value == NOT_AUTHORIZED
    wrong = Client(broker.host, broker.port, "scheduler", "not-the-password", client_id="x").connect()
    assert not wrong.accepted and wrong.connack.value == NOT_AUTHORIZED
    nobody = Client(broker.host, broker.port, "mallory", "whatever").connect()
    assert not nobody.accepted
    right = login(broker, "scheduler")
    assert right.accepted
    right.close()
    assert len(broker.refusals()) == 3
    assert broker.logins() == [("scheduler", "scheduler")]  # the probe fixture is not requested here


def test_a_bus_with_a_wrong_password_says_so_and_never_counts_as_connected(broker, tmp_path, caplog):
    bad = tmp_path / "bad.password"
    bad.write_text("wrong\n")
    bad.chmod(0o600)
    bus = Bus(broker.client_settings(password_file=str(bad)), "rig1", "scheduler", options=BusOptions(announce=False))
    bus.start(wait_s=3)
    try:
        assert not bus.connected.is_set()
        assert "broker refused the connection as user scheduler" in caplog.text and str(bad) in caplog.text
        assert "wrong" not in caplog.text.replace(str(bad), "")  # never the password itself
    finally:
        bus.stop()


def _recorder_events(db) -> list[str]:
    return [e.id for e in query.iter_events(query.connect(db), source="fgc/rig1/tester")]


@pytest.mark.timeout(120)
def test_nobody_can_take_over_the_recorders_session(broker, probe, rig_config, stack, tmp_path):
    """The recorder's queued session survives other users connecting with its client id; only the
    recorder's own user resumes it, and it gets what was published while it was down."""
    s = stack(rig_config(recorder={"gap_grace_ms": 0}))
    s.start("recorder")
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status", timeout=20)
    assert s.stop("recorder") == 0
    sent = [
        envelope_bytes("fgc/rig1/tester", "fgc.motor.cmd.v1", {"command_id": f"c{i}", "action": "stop"}, i)
        for i in range(1, 11)
    ]
    for payload in sent:
        probe.send_raw("fgc/rig1/motor/cmd", payload)

    # other users asking for the recorder's client ids, to resume its session (clean start off: they
    # would get its queued messages) or to wipe it (clean start on)
    attempts = []
    for user in ("viewer", "operator", "dashboard"):
        for client_id in ("recorder", "fgc-rig1-recorder"):
            for clean in (False, True):
                c = Client(broker.host, broker.port, user, broker.password(user), client_id, clean).connect()
                attempts.append((user, client_id, clean, c.accepted, c.session_present))
                c.close()
    # every attempt got in, as itself: none found a session to resume
    assert all(ok and not present for _, _, _, ok, present in attempts), attempts
    assert all(cid == user for cid, user in broker.logins())  # the broker made each client id its user name
    # and the recorder's own name with a wrong password is refused
    assert not Client(broker.host, broker.port, "recorder", "guess", "recorder", False, 3600).connect().accepted

    s.start("recorder")
    ids = [__import__("json").loads(p)["id"] for p in sent]
    db = tmp_path / "run" / "events.sqlite"
    probe.wait_for(lambda _: _recorder_events(db) == ids, timeout=30, what="the events queued for the recorder")
    assert ("recorder", "recorder") in broker.logins()


def test_without_the_client_id_binding_another_user_takes_the_session_over(tmp_path):
    """The control experiment: Mosquitto alone lets any user resume any client id's session."""
    b = Broker(tmp_path / "unbound", conf_edit=lambda c: c.replace("use_username_as_clientid true\n", "")).start()
    try:
        victim = Client(b.host, b.port, "recorder", b.password("recorder"), "fgc-rig1-recorder", False, 3600).connect()
        victim.subscribe("fgc/#")
        victim.close()
        thief = Client(b.host, b.port, "viewer", b.password("viewer"), "fgc-rig1-recorder", False, 3600).connect()
        assert thief.accepted and thief.session_present  # what use_username_as_clientid prevents
        thief.close()
    finally:
        b.stop()
