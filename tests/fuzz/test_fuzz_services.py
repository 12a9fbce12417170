"""Fuzz: the scheduler shell (+ its core), the motor-gateway's command handler, the encoder-worker's frame
handler, the firmware telemetry parser and the uplink's control handler. No exception escapes, nothing hangs,
every reject is reported."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

import firmware_protocol as protocol
from encoder_worker import spool
from encoder_worker.config import EncoderWorkerSettings
from encoder_worker.service import EncoderWorker, spool_file_for
from fgc_common import registry
from fgc_common.registry import ERRORS, EventType
from motor_gateway.config import AxisCalibration, MotorGatewaySettings
from motor_gateway.core import GatewayCore
from motor_gateway.service import MotorGateway
from scheduler.config import SchedulerSettings
from scheduler.service import SchedulerService

from .inputs import RIG, RecordingBus, messages, service_config, store

CODES = {str(c) for c in ERRORS}
SCHEDULER_TOPICS = [
    registry.kind(t).topic_for(RIG, label="cam0", service="camera_service")
    for t in (
        EventType.MOTOR_TELEMETRY,
        EventType.MOTOR_EVENT,
        EventType.CAMERA_FRAME,
        EventType.CAMERA_STATUS,
        EventType.SERVICE_STATUS,
        EventType.CONTROL_SET,
        EventType.SCHEDULER_STATE,
    )
]


STATE_TOPIC = f"fgc/{RIG}/scheduler/state"
SERVICE_TOPIC = f"fgc/{RIG}/camera_service/status"


def _scheduler() -> SchedulerService:
    svc = SchedulerService(service_config("scheduler", SchedulerSettings(restore_wait_s=0.0)))
    svc.bus = RecordingBus("scheduler")
    svc.subscribe()  # the real handlers; the core is fed synchronously by the test
    return svc


@given(st.lists(messages(topics=SCHEDULER_TOPICS), min_size=1, max_size=4))
def test_scheduler_shell_and_core_survive_and_report(msgs):
    svc = _scheduler()
    now = time.monotonic()
    for i, (topic, payload, retained) in enumerate(msgs):
        errors, queued = len(svc.bus.errors()), svc._queue.qsize()
        svc.bus.feed(topic, payload, retained)
        # each message was queued for the core or answered with an error event, unless it is one the
        # shell ignores on purpose: a live copy of our own state (an echo) or an empty retained one (the
        # retained state cleared), a camera-service status
        ignorable = (topic == STATE_TOPIC and (not retained or not payload)) or topic == SERVICE_TOPIC
        assert len(svc.bus.errors()) > errors or svc._queue.qsize() > queued or ignorable
        while not svc._queue.empty():
            for out in svc.core.handle(svc._queue.get_nowait(), now + i, 1_765_000_000_000 + i):
                svc._emit(out)
    assert all(e["code"] in CODES for e in svc.bus.errors())
    assert not [e for e in svc.bus.errors() if e["code"] in ("handler.exception", "scheduler.internal")]


def _gateway() -> MotorGateway:
    axis = AxisCalibration(counts_per_degree=100.0, min_deg=-180.0, max_deg=180.0)
    settings = MotorGatewaySettings(yaw=axis, pitch=AxisCalibration(counts_per_degree=100.0, min_deg=-45, max_deg=90))
    gw = MotorGateway(service_config("motor_gateway", settings), bus=RecordingBus("motor_gateway"))
    gw.subscribe()
    gw.core.on_link_up("fuzz", 0.0)
    return gw


CMD_TOPIC = f"fgc/{RIG}/motor/cmd"


@given(messages(types=[EventType.MOTOR_CMD], topics=[CMD_TOPIC]))
def test_motor_gateway_answers_or_reports_every_command(msg):
    topic, payload, retained = msg
    gw = _gateway()
    gw.bus.feed(topic, payload, retained)
    events = gw.bus.of_type(EventType.MOTOR_EVENT)
    errors = gw.bus.errors()
    assert events or errors  # accepted/rejected (no port: rejected on write) or an fgc.error
    assert all(e["code"] in CODES and e["code"] != "handler.exception" for e in errors)
    assert all(e["kind"] == "rejected" for e in events)  # nothing reaches a firmware in this test


def _encoder() -> EncoderWorker:
    root = Path(tempfile.mkdtemp(prefix="fgc-fuzz-enc-"))
    settings = EncoderWorkerSettings(spool_dir=str(root / "spool"), output_dir=str(root / "data"), instance="fuzz")
    w = EncoderWorker(service_config("encoder_worker", settings))
    w.bus = RecordingBus(w.service_name)
    w.spool_dir.mkdir(parents=True)
    w.bus.subscribe_event(EventType.CAMERA_FRAME, w._on_frame, share_group="encoders")
    return w


_ENC = _encoder()
FRAME_TOPICS = [f"fgc/{RIG}/camera/cam0/frame", f"fgc/{RIG}/camera/cam1/frame"]


@given(messages(types=[EventType.CAMERA_FRAME], topics=FRAME_TOPICS))
def test_encoder_frame_handler_queues_or_reports(msg):
    w = _ENC
    topic, payload, retained = msg
    errors, waiting = len(w.bus.errors()), len(w.backlog)
    w.bus.feed(topic, payload, retained)
    if len(w.bus.errors()) == errors and len(w.backlog) == waiting:
        # neither queued nor reported: only a valid event naming a file that is queued already
        env = store().parse(payload)
        assert str(spool_file_for(env["data"], w.spool_dir)) in w.backlog
    assert all(e["code"] in CODES and e["code"] != "handler.exception" for e in w.bus.errors())


@given(st.binary(max_size=400))
def test_spool_parser_refuses_with_a_code(data):
    try:
        spool.parse(spool.MAGIC + data if data[:1] == b"\0" else data)
    except spool.SpoolError as exc:
        assert exc.code in CODES


lines = st.one_of(
    st.binary(max_size=300),
    st.from_regex(rb"\AST Y:[0-9],[+-]?[0-9]{1,12},[0-9]{1,6}( P:[0-9],[+-]?[0-9]{1,12},[0-9]{1,6})?\Z"),
    st.from_regex(rb"\A(OK|ERR) [A-Z?]{1,20}( .{0,40})?\Z"),
)


@given(st.lists(lines, max_size=8), st.integers(1, 64))
def test_firmware_telemetry_parser_and_gateway_core(chunks, cut):
    core = GatewayCore(
        AxisCalibration(counts_per_degree=100.0, min_deg=-180, max_deg=180).axis("yaw"),
        AxisCalibration(counts_per_degree=100.0, min_deg=-45, max_deg=90).axis("pitch"),
    )
    core.on_link_up("fuzz", 0.0)
    buf = protocol.LineBuffer()
    stream = b"\n".join(chunks) + b"\n"
    for i in range(0, len(stream), cut):
        for line in buf.feed(stream[i : i + cut]):
            if isinstance(line, bytes):
                try:
                    protocol.parse_line(line)
                except protocol.ProtocolError as exc:
                    assert exc.reason
            for out in core.on_line(line, float(i), 1_765_000_000_000):
                store().validate_data(out.type, out.data)  # what the gateway would publish is valid
    assert buf.pending <= protocol.MAX_LINE_BYTES


def _uplink():
    from tests.uplink.fakes import SitePg, SiteS3
    from uplink.config import UplinkSettings
    from uplink.service import Uplink

    root = Path(tempfile.mkdtemp(prefix="fgc-fuzz-uplink-"))
    up = Uplink(service_config("uplink", UplinkSettings(state_path=str(root / "uplink.sqlite"))),
                bus=RecordingBus("uplink"), pg=SitePg(), s3=SiteS3(), threaded=False,
                store_path=str(root / "none.sqlite"), output_dir=str(root))  # fmt: skip
    up.bus.subscribe_event(EventType.CONTROL_SET, up._on_control, on_invalid=up._on_invalid_control)
    return up


_UP = _uplink()


@given(messages(types=[EventType.CONTROL_SET], topics=[f"fgc/{RIG}/control/set"]))
def test_uplink_control_handler_answers_its_own_or_reports(msg):
    topic, payload, retained = msg
    before = len(_UP.bus.errors())
    _UP.bus.feed(topic, payload, retained)
    errors = _UP.bus.errors()[before:]
    assert all(e["code"] in CODES and e["code"] != "handler.exception" for e in errors)
    assert _UP.paused in (True, False)
