"""The site dashboard's pure cores and its control shell, without a site: the fleet read model (online by
silence, the row of a rig, sorting and filtering), the coverage mosaic, the SVG plots, and control
requests on the FakeBus (exact publishes out; per-rig refusal; no answer -> expiry said, then expired)."""

from __future__ import annotations

import json

import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType
from fgc_testing.fakebus import FakeBroker, FakeBus
from site_dashboard import plots
from site_dashboard.config import OperatorAccount, SiteDashboardSettings
from site_dashboard.controls import EXPIRY_S, Controls, request_data
from site_dashboard.fleet import Fleet, RigStats, rig_of, select
from site_dashboard.mosaic import mosaic

T = EventType
NOW = 1_800_000_000_000


def env(rig: str, service: str, type_: str, data: dict, ms: int = NOW) -> dict:
    return make_envelope(f"fgc/{rig}/{service}", type_, data, 1, time_ms=ms)


SCHED = {"control_code": 0, "active": True, "phase": "settling", "grid_index": 2, "interval_s": 1.0}
UPLINK = {
    "site": "s",
    "paused": False,
    "links": {"postgres": "up", "s3": "down"},
    "lag": {"events": 7, "telemetry": 100, "images": 3, "bytes": 9, "oldest_unsent_s": 12.5},
    "cursors": {"events": 1, "telemetry": 1},
    "shipped": {"events": 1, "duplicates": 0, "objects": 0, "bytes": 0},
    "bandwidth_bytes_s": 0,
    "disk_free_bytes": 123,
}


def test_a_rig_is_online_while_heard_and_offline_with_how_long_after_silence():
    f = Fleet(offline_after_s=5)
    f.apply("fgc/rigA/scheduler/state", env("rigA", "scheduler", T.SCHEDULER_STATE, SCHED), True, NOW)
    assert not f.online("rigA", NOW)  # a retained copy says nothing about now
    f.apply("fgc/rigA/uplink/state", env("rigA", "uplink", T.UPLINK_STATE, UPLINK), False, NOW)
    assert f.tick(NOW) == [("rigA", True)] and f.tick(NOW + 1000) == []
    row = f.row("rigA", NOW + 1000)
    assert row["online"] and row["mode"] == "scan" and row["phase"] == "settling"
    assert (row["lag_events"], row["lag_images"], row["oldest_unsent_s"], row["disk_free_bytes"]) == (7, 3, 12.5, 123)
    assert row["links"] == {"postgres": "up", "s3": "down"}
    assert f.tick(NOW + 6000) == [("rigA", False)]
    assert f.row("rigA", NOW + 9000)["offline_for_s"] == 9.0


def test_the_row_takes_the_newer_last_capture_of_the_bus_and_the_database():
    f = Fleet(offline_after_s=5)
    stored = {
        "capture_id": "c9",
        "label": "cam0",
        "path": "cam0/9.jxl",
        "unix_ms": NOW - 10,
        "yaw_deg": 0.0,
        "pitch_deg": 0.0,
        "width": 1,
        "height": 1,
        "bytes": 1,
        "encode_ms": 1.0,
        "thumbnail_path": "x",
    }
    f.apply("fgc/rigA/image/cam0/stored", env("rigA", "encoder_worker", T.IMAGE_STORED, stored), False, NOW)
    older = RigStats(
        captures_per_hour=40,
        last_capture_id="c1",
        last_capture_ms=NOW - 5000,
        last_label="cam1",
        thumb_capture_id="c1",
        thumb_label="cam1",
    )
    row = f.row("rigA", NOW, older)
    assert (row["last_capture_id"], row["last_label"]) == ("c9", "cam0")
    assert row["captures_per_hour"] == 40
    assert (row["thumb_capture_id"], row["thumb_label"]) == ("c1", "cam1")  # the S3 store's newest thumbnail
    newer = RigStats(last_capture_id="c10", last_capture_ms=NOW, last_label="cam1")
    assert f.row("rigA", NOW, newer)["last_capture_id"] == "c10"


def test_rows_list_rigs_known_only_to_the_database_and_sort_with_missing_values_last():
    f = Fleet(offline_after_s=5)
    f.apply("fgc/rigB/uplink/state", env("rigB", "uplink", T.UPLINK_STATE, UPLINK), False, NOW)
    rows = f.rows(NOW, {"rigA": RigStats(open_errors=2)}, ["rigC"])
    assert [r["rig"] for r in rows] == ["rigA", "rigB", "rigC"]
    assert [r["rig"] for r in select(rows, sort="lag_events", desc=True)] == ["rigB", "rigA", "rigC"]
    assert [r["rig"] for r in select(rows, sort="open_errors", desc=True)] == ["rigA", "rigB", "rigC"]
    assert [r["rig"] for r in select(rows, state="online")] == ["rigB"]
    assert [r["rig"] for r in select(rows, q="C")] == ["rigC"]
    assert [r["rig"] for r in select(rows, sort="'; DROP TABLE")] == ["rigA", "rigB", "rigC"]
    assert rig_of("fgc/rigA/x") == "rigA" and rig_of("other/rigA/x") is None and rig_of("fgc//x") is None


def test_the_mosaic_lays_each_grid_index_out_by_pitch_and_yaw():
    rows = [
        {
            "grid_index": i,
            "yaw_deg": y,
            "pitch_deg": p,
            "label": lb,
            "capture_id": f"c{i}{lb}",
            "unix_ms": i,
            "thumb": True,
        }
        for i, (y, p) in enumerate([(-10, 0), (0, 0), (10, 0), (10, 20)])
        for lb in ("cam0", "cam1")
    ]
    m = mosaic(rows)
    assert m["yaws"] == [-10, 0, 10] and m["pitches"] == [20, 0] and m["waypoints"] == 4
    top = m["rows"][0]["cells"]
    assert [c["grid_index"] for c in top] == [None, None, 3] and top[0]["images"] == {}
    assert set(m["rows"][1]["cells"][1]["images"]) == {"cam0", "cam1"}


def test_plots_hold_only_numbers():
    svg = plots.bars([0, 3, 1], label="captures <script>")
    assert svg.count("<rect") == 2 and "<script>" not in svg and "max 3" in svg
    line = plots.line([(0, 1.0), (1, None), (2, 4.0), (3, 2.0)], 4, label="lag")
    assert line.count("<polyline") == 2


def result(rig: str, corr: str, accepted: bool, reason: str | None = None) -> bytes:
    data = {"correlation_id": corr, "request_id": "r", "accepted": accepted, **({"reason": reason} if reason else {})}
    return json.dumps(env(rig, "scheduler", T.CONTROL_RESULT, data)).encode()


def test_a_control_request_goes_to_each_rig_the_account_may_steer_and_is_answered_per_rig():
    broker = FakeBroker()
    bus = FakeBus(broker, "site", "site_dashboard")
    clock = [NOW]
    controls = Controls({"alice": bus}, timeout_s=0.5, clock=lambda: clock[0])
    controls.start()
    alice = OperatorAccount(name="alice", rigs=["rigA", "rigC"])
    answered = []

    def answer(msg) -> None:  # the rigs' schedulers: rigA accepts, rigC never answers
        d = json.loads(msg.payload)["data"]
        if msg.topic == "fgc/rigA/control/set":
            answered.append(d["correlation_id"])
            controls.on_result("rigB", json.loads(result("rigB", d["correlation_id"], True))["data"])  # wrong rig
            controls.on_result("rigA", json.loads(result("rigA", d["correlation_id"], True))["data"])

    sched = FakeBus(broker, "rigA", "scheduler")
    sched.subscribe_raw("fgc/+/control/set", answer)
    sched.start()
    req = controls.send(alice, ["rigA", "rigB", "rigC"], request_data("point", heading=5))
    got = {r.rig: r.view(clock[0]) for r in req.rigs}
    assert got["rigA"]["status"] == "accepted"
    assert got["rigB"]["status"] == "refused" and got["rigB"]["sent_ms"] is None  # nothing sent
    assert got["rigC"]["status"] == "no_answer" and "expires at" in got["rigC"]["reason"]
    sent = [m for m in broker.sent if m.topic.endswith("/control/set")]
    assert [m.topic for m in sent] == ["fgc/rigA/control/set", "fgc/rigC/control/set"]
    assert all(m.expiry_s == EXPIRY_S for m in sent)
    assert sent[0].envelope["data"] == {"correlation_id": answered[0], "control_code": 1, "target_hdg": 5}
    clock[0] += EXPIRY_S * 1000 + 1
    late = controls.recent()[0]["results"][2]
    assert late["status"] == "expired" and "never executed later" in late["reason"]


def test_config_refuses_unknown_keys_bad_rig_names_and_twice_the_same_account():
    import pytest
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        SiteDashboardSettings(operators=[{"name": "a", "rigs": ["x/y"]}])
    with pytest.raises(ValidationError):
        SiteDashboardSettings(operators=[{"name": "a"}, {"name": "a"}])
    with pytest.raises(ValidationError):
        SiteDashboardSettings(prot=1)
    assert OperatorAccount(name="o", rigs=["*"]).may_steer("anything")


def test_the_site_reads_the_same_operator_accounts_as_the_dashboard_and_names_a_bad_one(tmp_path):
    from fgc_common.config import ConfigError
    from fgc_site.config import load_operators
    from site_dashboard.config import load_dashboard

    toml = tmp_path / "site.toml"
    toml.write_text('[dashboard]\nport = 0\noperators = [{name = "alice", rigs = ["rig1"]}, {name = "ops"}]\n')
    assert load_operators(toml) == load_dashboard(toml).operators
    assert [(a.name, a.rigs) for a in load_operators(toml)] == [("alice", ["rig1"]), ("ops", [])]
    toml.write_text('[site]\nname = "s"\n')
    assert load_operators(toml) == [] and load_dashboard(toml).operators == []
    toml.write_text('[dashboard]\noperators = [{name = "a"}, {name = "a"}]\n')
    for load in (load_operators, load_dashboard):
        with pytest.raises(ConfigError, match=r"\[dashboard\] operators: .*operator names appear twice: \['a'\]"):
            load(toml)


def test_each_operator_account_is_a_central_broker_user_that_writes_only_its_rigs_control_topics():
    from fgc_site.central_broker import render_acl

    acl = render_acl(["rig1", "rig2"], {"site_op_alice": ["rig1"], "site_op_ops": ["+"]})
    alice = acl.split("user site_op_alice\n", 1)[1].split("\n\n", 1)[0].splitlines()
    assert alice == ["topic write fgc/rig1/control/set", "topic read fgc/+/control/result"]
    ops = acl.split("user site_op_ops\n", 1)[1].split("\n\n", 1)[0].splitlines()
    assert ops[0] == "topic write fgc/+/control/set"


def test_beyond_loopback_the_site_dashboard_serves_only_https(tmp_path):
    import subprocess

    from dashboard.serving import site_tls
    from fgc_common.config import ConfigError
    from fgc_common.provision import CERTS_SCRIPT

    assert site_tls("127.0.0.1", "", "", tmp_path, "here") is None  # loopback: plain HTTP
    with pytest.raises(ConfigError, match="serves only HTTPS"):
        site_tls("0.0.0.0", "", "", tmp_path / "none", "here")
    subprocess.run(["bash", str(CERTS_SCRIPT), "server", str(tmp_path), "localhost", "127.0.0.1"], check=True)
    pair = site_tls("0.0.0.0", "", "", tmp_path, "here")
    assert pair is not None and pair.cert == (tmp_path / "server.crt").absolute()
