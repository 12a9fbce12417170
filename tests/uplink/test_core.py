"""The uplink's pure core: staging rows, lanes, upload order, checksums, control requests, state data."""

from __future__ import annotations

import base64
import hashlib
import json

import jsonschema

from fgc_common.schemas import store
from fgc_common.site_registry import LANE_EVENTS, LANE_TELEMETRY, lane_of, object_key
from uplink.core import (
    Image,
    Lag,
    StoreRow,
    checksum_b64,
    existing_matches,
    next_lane,
    next_uploads,
    staging_row,
    state_data,
    uplink_request,
)
from uplink.pacing import TokenBucket


def row(payload: bytes, pos: int = 7) -> StoreRow:
    return StoreRow(pos, "id-1", "fgc.error.v1", "fgc/r1/x", 3, "2026-12-13T02:45:40.123Z", payload)


def test_staging_row_carries_the_data_object_as_json_text_and_the_store_position():
    env = {"id": "id-1", "data": {"a": 1, "b": "é"}}
    got = staging_row("r1", row(json.dumps(env).encode()))
    assert got[:7] == ("r1", "id-1", "fgc.error.v1", "fgc/r1/x", 3, "2026-12-13T02:45:40.123Z", 7)
    assert json.loads(got[7]) == {"a": 1, "b": "é"}


def test_a_nul_character_becomes_u_fffd_since_jsonb_cannot_hold_it():
    got = staging_row("r1", row(b'{"data": {"s": "a\\u0000b"}}'))
    assert json.loads(got[7]) == {"s": "a\ufffdb"}


def test_an_unparsable_stored_payload_still_ships_with_its_id():
    got = staging_row("r1", row(b"\xff not json"))
    assert got[1] == "id-1"
    assert base64.b64decode(json.loads(got[7])["fgc_unparsed"]) == b"\xff not json"


def test_every_other_event_goes_ahead_of_telemetry():
    assert lane_of("fgc.motor.telemetry.v1") == LANE_TELEMETRY
    assert lane_of("fgc.image.stored.v1") == LANE_EVENTS
    assert next_lane({LANE_EVENTS: True, LANE_TELEMETRY: True}) == LANE_EVENTS
    assert next_lane({LANE_EVENTS: False, LANE_TELEMETRY: True}) == LANE_TELEMETRY
    assert next_lane({LANE_EVENTS: False, LANE_TELEMETRY: False}) is None


def img(n: int, thumb: bool = True) -> Image:
    return Image(f"ev{n}", f"cam0/{1000 + n}.jxl", "cam0", f"c{n}", 1000 + n, 10, "ab" * 32, thumb)


def test_thumbnails_newest_first_then_the_backlog_oldest_first():
    images = [img(1), img(2), img(3, thumb=False)]
    todo = next_uploads(list(reversed(images)), images, {("ev2", "jxl")}, 10)
    assert [(u.image.stored_event_id, u.part) for u in todo] == [
        ("ev2", "thumb"),
        ("ev1", "thumb"),
        ("ev1", "jxl"),
        ("ev1", "sidecar"),
        ("ev2", "sidecar"),
        ("ev3", "jxl"),
        ("ev3", "sidecar"),
    ]
    assert len(next_uploads(list(reversed(images)), images, set(), 2)) == 2


def test_object_keys_sit_beside_each_other_under_the_rig():
    i = Image("e", "cam1/1765593940123-1.jxl", "cam1", "c", 1, 1, None, True)
    assert i.key("rigA", "jxl") == "rigA/cam1/1765593940123-1.jxl" == object_key("rigA", "cam1", i.stem, "jxl")
    assert i.key("rigA", "thumb") == "rigA/cam1/1765593940123-1.thumb.jpg"
    assert i.rel("sidecar") == "cam1/1765593940123-1.json"


def test_an_existing_object_counts_as_done_only_with_the_same_sha256():
    sha = hashlib.sha256(b"x").hexdigest()
    assert checksum_b64(sha) == base64.b64encode(hashlib.sha256(b"x").digest()).decode()
    assert existing_matches({"ChecksumSHA256": checksum_b64(sha)}, sha)
    assert not existing_matches({"ChecksumSHA256": checksum_b64("00" * 32)}, sha)
    assert existing_matches({"Metadata": {"sha256": sha}}, sha)
    assert not existing_matches({}, sha)


def test_the_uplink_answers_only_requests_that_are_its_own():
    assert uplink_request({"uplink_active": False}) == (False, True)
    assert uplink_request({"uplink_active": True, "correlation_id": "c"}) == (True, True)
    assert uplink_request({"uplink_active": True, "active": False}) == (True, False)
    assert uplink_request({"active": False}) == (None, False)


def test_state_data_validates_against_its_schema():
    schema = store().data_schema("fgc.uplink.state.v1") if hasattr(store(), "data_schema") else None
    data = state_data(
        site="site1",
        paused=False,
        links={"postgres": "up", "s3": "down"},
        lag=Lag(1, 2, 3, 4, 5.5),
        cursors={"events": 9},
        shipped={"events": 1},
        bandwidth=0,
        reason="s3: refused",
    )
    assert data["cursors"] == {"events": 9, "telemetry": 0}
    assert data["lag"]["oldest_unsent_s"] == 5.5
    path = "schemas/events/fgc.uplink.state.v1.json"
    from tests.harness.broker import REPO

    jsonschema.validate(data, schema or json.loads((REPO / path).read_text()))


def test_the_token_bucket_holds_the_average_to_its_rate():
    b = TokenBucket(rate=1000.0, burst=500.0)
    now, waited = 0.0, 0.0
    for _ in range(20):
        w = b.take(400, now)
        waited += w
        now += w
    # 8000 bytes at 1000 B/s, 500 of them free as the first burst
    assert abs(now - 7.5) < 1e-6
    assert TokenBucket(0, 0).take(10**9, 0.0) == 0.0


def test_copy_text_escapes_what_copy_text_format_escapes():
    from uplink.core import copy_text

    rows = [("rigA", "id1", "t", "s", 3, "2026-01-01T00:00:00.000Z", 7, '{"m":"a\\tb"}'),
            ("rigA", "id2", "t\\x", "line\nnext\r", 4, None, 8, "{}")]  # fmt: skip
    assert copy_text(rows) == (
        b'rigA\tid1\tt\ts\t3\t2026-01-01T00:00:00.000Z\t7\t{"m":"a\\\\tb"}\n'
        b"rigA\tid2\tt\\\\x\tline\\nnext\\r\t4\t\\N\t8\t{}\n"
    )
    assert copy_text([]) == b""
    assert copy_text([("é",)]) == "é\n".encode()
