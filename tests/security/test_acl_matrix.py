"""The ACL file against the real broker: for every event type and every user of the rig, a publish is
let through or dropped, and a delivery happens or not, exactly as the role table (fgc_common.access,
docs/security.md) says. tests/security/test_access_rules.py checks that table against the policy."""

from __future__ import annotations

import pytest

from fgc_common import access, registry
from tests.harness.broker import Broker

from .helpers import NOT_AUTHORIZED, envelope_bytes, login

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

RIG = "rig1"
SENTINEL = "fgc-test/sentinel"  # readable by every user on this test broker only: "all earlier ones arrived"
USERS = access.users()


def topic(kind: registry.EventKind, service: str) -> str:
    params = {p: ("cam0" if p == "label" else service) for p in kind.params}
    return kind.topic_for(RIG, **params)


def cases(user: str, role: access.Role) -> list[tuple[str, str, bool]]:
    """(event type, topic, may publish) for `user`: every channel, and for the per-service status
    both its own topic and another service's."""
    other = "scheduler" if user != "scheduler" else "recorder"
    out = []
    for k in registry.EVENTS:
        if "service" in k.params:
            out.append((k.type, topic(k, user), role.publishes(k)))
            out.append((k.type, topic(k, other), role.writes_all and role.publishes(k)))  # never another's status
        else:
            out.append((k.type, topic(k, ""), role.publishes(k)))
    return out


@pytest.fixture
def acl_broker(tmp_path):
    b = Broker(tmp_path / "mq", extra_acl=f"\n# tests only\npattern read {SENTINEL}\n").start()
    yield b
    b.stop()


def test_every_user_may_publish_exactly_what_the_table_says(acl_broker):
    observer = login(acl_broker, "test_probe", client_id="observer")
    observer.subscribe("#")
    wrong = []
    try:
        for user, role in USERS.items():
            c = login(acl_broker, user)
            assert c.accepted, user
            expect = cases(user, role)
            for event_type, t, allowed in expect:
                rc = c.publish(t, envelope_bytes(f"fgc/{RIG}/{user}", event_type, {}))
                if (rc != NOT_AUTHORIZED) != allowed:
                    wrong.append(f"{user} -> {t}: PUBACK {rc}, table says {'allow' if allowed else 'deny'}")
            c.close()
            # every publish was acknowledged, so it was queued to the observer before this sentinel
            mark = f"{SENTINEL}/{user}"
            observer.publish(mark, b"")
            observer.wait(lambda: mark in observer.topics(), what=f"the sentinel after {user}")
            seen = observer.topics()
            got = seen[: seen.index(mark)]
            want = [t for _, t, allowed in expect if allowed]
            if got != want:
                wrong.append(f"{user}: the observer saw {got}, the table allows {want}")
            observer.messages.clear()
    finally:
        observer.close()
    assert not wrong, "\n".join(wrong)


def test_every_user_reads_exactly_what_the_table_says(acl_broker):
    feeder = login(acl_broker, "test_probe", client_id="feeder")
    wrong = []
    try:
        for user, role in USERS.items():
            c = login(acl_broker, user)
            c.subscribe("#")  # the broker grants any subscription and filters each delivery by the ACL
            sent = []
            for k in registry.EVENTS:
                t = topic(k, "scheduler")
                feeder.publish(t, envelope_bytes("fgc/rig1/test_probe", k.type, {}))
                sent.append((t, role.reads(k)))
            feeder.publish(SENTINEL, b"")
            c.wait(lambda: SENTINEL in c.topics(), what=f"the sentinel at {user}")
            got = [t for t in c.topics() if t != SENTINEL]
            want = [t for t, readable in sent if readable]
            if got != want:
                wrong.append(f"{user}: received {got}, the table says {want}")
            c.close()
    finally:
        feeder.close()
    assert not wrong, "\n".join(wrong)
