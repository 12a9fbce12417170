"""Replay to a second real broker (original ids, rig/prefix rewrite, duplicates there) and MCAP export read back."""

from __future__ import annotations

import json

import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader

from fgc_common.config import BrokerSettings, load_config
from fgc_common.schemas import store
from recorder import query
from recorder.config import RecorderSettings
from recorder.mcap_export import channel_schema, export
from recorder.replay import ReplayError, due_s, replay, rewrite_topic
from recorder.service import Recorder
from tests.harness.broker import Broker
from tests.harness.bus_probe import Probe
from tests.harness.wait import wait_until

from .helpers import CMD_TOPIC, TRIGGER_TOPIC, envelope, raw


def test_rewrite_topic_and_pacing_are_pure():
    assert rewrite_topic("fgc/rig1/motor/cmd", "rig1", "rig9") == "fgc/rig9/motor/cmd"
    assert rewrite_topic("fgc/rig1/motor/cmd", "rig1", None, "replay/") == "replay/fgc/rig1/motor/cmd"
    assert rewrite_topic("fgc/rig10/x", "rig1", "rig9") == "fgc/rig10/x"  # only the exact rig segment
    assert due_s(1000, 3000, 1.0) == 2.0 and due_s(1000, 3000, 10.0) == 0.2 and due_s(1000, 3000, 0) == 0.0
    assert due_s(1000, 900, 1.0) == 0.0


@pytest.mark.integration
def test_replay_to_a_second_broker_keeps_ids_payloads_and_the_range(recorded, broker2):
    db, sent = recorded
    p2 = Probe(broker2.host, broker2.port, topic="#", client_id="probe-b")
    try:
        conn = query.connect(db)
        result = replay(
            conn,
            broker2.client_settings(),
            from_rig="rig1",
            speed=0,
            source="fgc/rig1/tester",
            since_ms=1_700_000_000_500,
            until_ms=1_700_000_003_100,
        )
        want = [e for e in sent if 1_700_000_000_500 <= _ms(e) < 1_700_000_003_100]
        assert result.published == result.acknowledged == len(want) == 17
        got = p2.wait_for(lambda msgs: msgs if len(msgs) >= len(want) else None, what="the replayed range")
        assert [m.json["id"] for m in got] == [e["id"] for e in want]
        assert [m.payload for m in got] == [raw(e) for e in want]  # byte for byte
        assert got[0].topic == CMD_TOPIC and got[-1].topic == TRIGGER_TOPIC and not any(m.retained for m in got)
    finally:
        p2.close()


def _ms(env) -> int:
    from recorder.classify import time_ms_of

    return time_ms_of(env["time"])


@pytest.mark.integration
def test_replay_under_another_rig_and_prefix_and_a_recorder_there_sees_duplicates(recorded, broker2, tmp_path):
    db, sent = recorded
    b2 = broker2.client_settings()
    p2 = Probe(broker2.host, broker2.port, topic="#", client_id="probe-b")
    try:
        replay(query.connect(db), b2, from_rig="rig1", prefix="replay/", speed=0, source="fgc/rig1/tester")
        got = p2.wait_for(lambda m: m if len(m) >= len(sent) else None, what="prefixed replay")
        assert {m.topic for m in got} >= {"replay/fgc/rig1/motor/cmd", "replay/fgc/rig1/camera/cam0/frame"}
    finally:
        p2.close()
    # a recorder for rig "shadow" on the second broker: a second replay of the same range adds nothing
    cfg_path = tmp_path / "shadow.toml"
    cfg_path.write_text(
        f'[rig]\nname = "shadow"\n[broker]\nhost = "{broker2.host}"\nport = {broker2.port}\n'
        f'credentials_dir = "{broker2.credentials_dir}"\n'
        f'[recorder]\ndb_path = "{tmp_path / "shadow.sqlite"}"\n'
    )
    shadow = Recorder(load_config("recorder", RecorderSettings, cfg_path))
    shadow.start()
    try:
        for _ in range(2):
            replay(query.connect(db), b2, from_rig="rig1", to_rig="shadow", speed=0, source="fgc/rig1/tester")
        wait_until(lambda: shadow.counters.duplicates >= len(sent), what="the second replay as duplicates")
        conn = query.connect(shadow.store.path)
        ids = [e.id for e in query.events(conn, source="fgc/rig1/tester")]
        assert ids == [e["id"] for e in sent]
        assert {e.topic for e in query.events(conn, source="fgc/rig1/tester")} >= {"fgc/shadow/motor/cmd"}
        assert shadow.counters.rejected == 0
    finally:
        shadow.stop()


@pytest.mark.integration
def test_replay_at_speed_follows_the_receive_times(recorded, broker2):
    db, _ = recorded
    slept: list[float] = []
    clock = [0.0]

    def fake_sleep(s: float) -> None:  # the schedule, without spending the time
        slept.append(s)
        clock[0] += s

    conn = query.connect(db)
    evs = query.events(conn, source="fgc/rig1/tester")
    span_s = (evs[-1].received_ms - evs[0].received_ms) / 1000
    replay(
        conn,
        broker2.client_settings(),
        from_rig="rig1",
        speed=10,
        source="fgc/rig1/tester",
        sleep=fake_sleep,
        monotonic=lambda: clock[0],
    )
    assert sum(slept) == pytest.approx(span_s / 10, abs=1e-6)


def test_replay_refuses_a_bad_prefix_and_an_unreachable_broker(tmp_path):
    conn = None
    with pytest.raises(ReplayError, match="prefix"):
        replay(conn, BrokerSettings(), from_rig="rig1", prefix="a/#/")
    from tests.harness.broker import free_port

    with pytest.raises(ReplayError, match="cannot reach"):
        replay(conn, BrokerSettings(port=free_port()), from_rig="rig1", connect_timeout_s=0.5)


@pytest.mark.integration
def test_mcap_export_reads_back_with_one_json_schema_channel_per_type(recorded, tmp_path):
    db, sent = recorded
    conn = query.connect(db)
    out = tmp_path / "rec.mcap"
    result = export(conn, out, store())
    by_type = query.counts_by_type(conn)
    assert result.channels == by_type and result.messages == sum(by_type.values())
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = summary.channels.values()
        assert sorted(c.topic for c in channels) == sorted(by_type)  # one channel per type
        assert {c.message_encoding for c in channels} == {"json"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        seen: dict[str, list[str]] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            env = json.loads(message.data)
            Draft202012Validator(json.loads(schema.data)).validate(env)  # the message fits its channel's schema
            assert channel.topic == env["type"] == schema.name
            assert message.publish_time == _ms(env) * 1_000_000
            seen.setdefault(env["type"], []).append(env["id"])
    assert seen["fgc.motor.cmd.v1"] == [e["id"] for e in sent if e["type"] == "fgc.motor.cmd.v1"]
    assert not (tmp_path / "rec.mcap.tmp").exists()


def test_channel_schema_hoists_defs_and_rejects_other_data():
    schema = channel_schema(store(), "fgc.motor.telemetry.v1")
    v = Draft202012Validator(schema)
    axis = {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 0, "standstill": True, "fault": False}
    good = envelope("fgc.motor.telemetry.v1", {"yaw": axis, "received_unix_ms": 1}, 1)
    v.validate(good)
    bad = dict(good, data={"yaw": {"state": "warp"}, "received_unix_ms": 1})
    assert list(v.iter_errors(bad))
    assert list(v.iter_errors(dict(good, type="fgc.motor.cmd.v1")))


@pytest.mark.integration
def test_publishes_another_brokers_acl_refuses_are_not_counted_as_acknowledged(recorded, tmp_path):
    # a broker with the default grant (replay/# only): each publish is acknowledged "not authorized"
    db, sent = recorded
    b3 = Broker(tmp_path / "mosquitto3").start()
    try:
        result = replay(query.connect(db), b3.client_settings(), from_rig="rig1", speed=0, source="fgc/rig1/tester")
        assert result.published == len(sent) and result.acknowledged == 0
    finally:
        b3.stop()
