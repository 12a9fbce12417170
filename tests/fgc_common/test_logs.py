"""The one log format every Python service writes (the C++ camera-service writes the same keys)."""

from __future__ import annotations

import json
import logging
import re

from fgc_common.logs import TEXT_FORMAT, JsonFormatter, TextFormatter


def record(**extra) -> logging.LogRecord:
    r = logging.LogRecord("fgc.scheduler.core", logging.INFO, __file__, 1, "capture %s taken", ("c1",), None)
    r.created = 1_797_130_000.123
    r.msecs = 123.0
    for k, v in extra.items():
        setattr(r, k, v)
    return r


def test_text_is_time_level_logger_message_and_key_value_extras():
    line = TextFormatter(TEXT_FORMAT).format(record(grid_index=3))
    want = r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,123 INFO fgc\.scheduler\.core: capture c1 taken grid_index=3"
    assert re.fullmatch(want, line), line


def test_json_is_one_object_with_utc_millisecond_time_and_the_extras():
    doc = json.loads(JsonFormatter().format(record(grid_index=3)))
    assert doc == {
        "time": "2026-12-13T02:46:40.123Z",
        "level": "INFO",
        "logger": "fgc.scheduler.core",
        "msg": "capture c1 taken",
        "grid_index": 3,
    }
