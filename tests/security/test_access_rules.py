"""The access policy as the issue states it, checked against what fgc_common.access derives from the
registry (pure: no broker). tests/security/test_acl_matrix.py then checks the real broker enforces it."""

from __future__ import annotations

import pytest

from fgc_common import access, registry
from fgc_common.provision import MosquittoSettings
from fgc_common.registry import EventType as T

ROLES = access.ROLES
SERVICES = ["motor_gateway", "scheduler", "camera_service", "encoder_worker", "recorder", "dashboard", "uplink"]


def publishers(event_type: str) -> set[str]:
    k = registry.kind(event_type)
    return {name for name, r in ROLES.items() if r.publishes(k) and not r.writes_all}


def readers(event_type: str) -> set[str]:
    k = registry.kind(event_type)
    return {name for name, r in ROLES.items() if r.reads(k)}


READ_ALL = {"recorder", "dashboard", "operator", "viewer"}


@pytest.mark.parametrize(
    ("event_type", "only"),
    [
        (T.MOTOR_CMD, {"scheduler"}),
        (T.CAMERA_TRIGGER, {"scheduler"}),
        (T.MOTOR_TELEMETRY, {"motor_gateway"}),
        (T.MOTOR_EVENT, {"motor_gateway"}),
        (T.CAMERA_FRAME, {"camera_service"}),
        (T.CAMERA_STATUS, {"camera_service"}),
        (T.IMAGE_STORED, {"encoder_worker"}),
        (T.CONTROL_SET, {"operator"}),
        (T.CONTROL_RESULT, {"scheduler", "uplink"}),  # the uplink answers its own pause/resume
        (T.SCHEDULER_STATE, {"scheduler"}),
        (T.RECORDER_GAP, {"recorder"}),
        (T.UPLINK_STATE, {"uplink"}),
        (T.UPLINK_UPLOADED, {"uplink"}),
        (T.UPLINK_UNSENT, {"uplink"}),
    ],
)
def test_only_the_owner_publishes_each_channel(event_type, only):
    assert publishers(event_type) == only
    assert not ROLES["replay"].publishes(registry.kind(event_type))  # by default not even replay
    assert access.replay_role(["fgc/+/#"]).publishes(registry.kind(event_type))  # only when granted


def test_replay_writes_only_under_replay_by_default():
    """Replay re-publishes raw recorded payloads: on the rig's topics it could plant a retained state or
    replay a motor command. By default it lands under replay/#, which no service reads; another rig's
    topics or the live ones only when a rig file grants them ([mosquitto] replay_topics)."""
    acl = access.render_acl(access.users())
    assert [ln for ln in _block(acl, "replay") if ln.startswith("topic")] == ["topic write replay/#"]
    granted = access.render_acl(access.users(replay_topics=["replay/#", "fgc/bench/#"]))
    assert [ln for ln in _block(granted, "replay") if ln.startswith("topic")] == [
        "topic write replay/#",
        "topic write fgc/bench/#",
    ]
    for bad in ("fgc/+/#/x", "fgc/a+/b", "$SYS/#", ""):
        with pytest.raises(ValueError):
            MosquittoSettings(replay_topics=[bad])


def test_status_and_errors_every_service_on_its_own_topic_only():
    assert publishers(T.SERVICE_STATUS) == set(SERVICES)
    assert publishers(T.ERROR) == set(SERVICES) | {"operator"}  # operators report bad answers, like services
    acl = access.render_acl(access.users())
    for user in ("motor_gateway", "scheduler", "camera_service", "recorder", "dashboard", "encoder_worker_2", "uplink"):
        block = _block(acl, user)
        assert f"topic write fgc/+/{user}/status" in block
        assert "topic write fgc/+/+/status" not in block and "topic write fgc/+/#" not in block
        assert [ln for ln in block if ln.endswith("/status") and ln.startswith("topic write")] == [
            f"topic write fgc/+/{user}/status"
        ] + (["topic write fgc/+/camera/+/status"] if user == "camera_service" else [])


def test_people_and_read_only_roles():
    for t in T:
        k = registry.kind(t)
        assert not ROLES["viewer"].publishes(k), t
        assert ROLES["viewer"].reads(k) and ROLES["operator"].reads(k) and ROLES["recorder"].reads(k)
        assert ROLES["operator"].publishes(k) == (t in (T.CONTROL_SET, T.ERROR))  # its requests, bad answers
        assert ROLES["dashboard"].publishes(k) == (t in (T.SERVICE_STATUS, T.ERROR))  # its own status
        assert not ROLES["replay"].reads(k)
    assert readers(T.CONTROL_RESULT) == READ_ALL | {"operator"}
    assert readers(T.MOTOR_CMD) == READ_ALL | {"motor_gateway"}


def test_the_recorder_reads_everything_and_publishes_only_its_own_events():
    block = _block(access.render_acl(access.users()), "recorder")
    assert block == [
        "topic write fgc/+/recorder/status",
        "topic write fgc/+/error",
        "topic write fgc/+/recorder/gap",
        "topic write fgc/+/retention/deleted",
        "topic read fgc/+/#",
    ]


def test_the_dashboards_two_users_and_the_default_user_set():
    users = access.users()
    assert users["dashboard"].name == "dashboard" and users["dashboard_control"].name == "operator"
    assert users["replay"].name == "replay" and users["operator"].name == "operator"
    assert [u for u in users if u.startswith("encoder_worker")] == [f"encoder_worker_{i}" for i in range(4)]
    assert "encoder_worker" not in users  # each replica is its own user
    assert not any(u.startswith("test") for u in users)  # test-only identities never exist in make run


def test_services_read_exactly_what_the_registry_says_they_consume():
    block = _block(access.render_acl(access.users()), "motor_gateway")
    assert [ln for ln in block if ln.startswith("topic read")] == ["topic read fgc/+/motor/cmd"]
    block = _block(access.render_acl(access.users()), "camera_service")
    assert [ln for ln in block if ln.startswith("topic read")] == ["topic read fgc/+/camera/cmd/trigger"]
    block = _block(access.render_acl(access.users()), "encoder_worker_0")
    assert [ln for ln in block if ln.startswith("topic read")] == ["topic read fgc/+/camera/+/frame"]


def test_every_channel_has_a_publisher_and_the_table_lists_every_type():
    for k in registry.EVENTS:
        assert publishers(k.type), k.type
    table = access.render_role_table()
    for k in registry.EVENTS:
        assert f"| `{k.type}` |" in table
    assert "| `fgc.motor.cmd.v1` | `fgc/{rig}/motor/cmd` | R | P |" in table


def test_a_new_channel_gets_its_rules_from_the_registry(monkeypatch):
    new = registry.EventKind(
        "fgc.test.thing.v1", "fgc/{rig}/thing/{label}", 1, False, ("scheduler",), "x", ("recorder",)
    )
    monkeypatch.setattr(registry, "EVENTS", (*registry.EVENTS, new))
    acl = access.render_acl(access.users())
    assert "topic write fgc/+/thing/+" in _block(acl, "scheduler")
    assert "topic write fgc/+/thing/+" not in _block(acl, "motor_gateway")


def _block(acl: str, user: str) -> list[str]:
    """The topic lines of one user's block in an ACL file."""
    lines = acl.splitlines()
    start = lines.index(f"user {user}") + 1
    out = []
    for ln in lines[start:]:
        if not ln.startswith("topic "):
            break
        out.append(ln)
    return out
