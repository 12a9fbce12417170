"""How the matrix tells, on a real broker, whether a service accepted a row or rejected it with which code.

By its errors (every consumer but the recorder): the row, then a sentinel (malformed JSON, unique) on
the same topic. MQTT keeps one client's messages on one topic in order and a service handles them in
order, so once the sentinel's fgc.error is out, every error the row caused is out too: none means it
was accepted, one means it was rejected with that code.
By its store (the recorder): the row lands in `events` or in `rejected` with a code.
"""

from __future__ import annotations

import hashlib
import sqlite3
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path

from fgc_common.registry import EventType
from tests.harness.bus_probe import Probe, Received
from tests.harness.wait import wait_until

from .matrix import ConsumeRow, sendable, topic_for

Verdict = list[str]  # the contract-level codes the row drew: [] accepted, [code] rejected


def _errors_from(msgs: list[Received], source: str) -> list[Received]:
    out = []
    for m in msgs:
        try:
            if m.type == EventType.ERROR and m.json["source"] == source:
                out.append(m)
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _contract_codes(errors: list[Received], topic: str) -> Verdict:
    # input.* and handler.* are about the message itself; a service's own codes (encoder.bad_spool_path,
    # camera.none_online, ...) mean its handler took the message: accepted by the contract
    codes = [e.data["code"] for e in errors if e.data["code"].startswith(("input.", "handler."))]
    wrong_topic = [e.data.get("topic") for e in errors if e.data.get("topic") not in (topic, None)]
    return codes + [f"(error names topic {t})" for t in wrong_topic]


def by_errors(probe: Probe, source: str, rows: list[ConsumeRow], **topic_params: str) -> dict[str, Verdict]:
    verdicts = {}
    for i, row in enumerate(rows):
        topic = topic_for(row.event_type, row.payload, **topic_params)
        before = len(probe.messages)
        probe.send_raw(topic, sendable(row.event_type, row.payload, row.expect is None, **topic_params))
        sentinel = f'{{"contract sentinel {i}"'
        probe.send_raw(topic, sentinel)

        def answered() -> bool:
            return any(e.data.get("input") == sentinel for e in _errors_from(probe.messages[before:], source))

        probe.wait_for(lambda _: answered(), 15, f"{source}'s answer to {row.id}")
        errors = [e for e in _errors_from(probe.messages[before:], source) if e.data.get("input") != sentinel]
        verdicts[row.id] = _contract_codes(errors, topic)
    return verdicts


def by_retained_restore(
    probe: Probe,
    source: str,
    rows: list[ConsumeRow],
    start: Callable[[], AbstractContextManager[object]],
    **topic_params: str,
) -> dict[str, Verdict]:
    """For a subscription that takes only the retained copy (the scheduler's own state): each row is
    left retained, then the service starts and answers with its state (and an error, if it rejected it)."""
    verdicts = {}
    for row in rows:
        topic = topic_for(row.event_type, row.payload, **topic_params)
        payload = sendable(row.event_type, row.payload, row.expect is None, **topic_params)
        probe.send_raw(topic, payload, retain=True)
        before = len(probe.messages)
        with start():
            probe.wait_for(
                lambda msgs: [
                    m
                    for m in msgs[before:]
                    if m.topic == topic and m.payload != payload and m.payload and m.json["source"] == source
                ],
                15,
                f"{source}'s state after {row.id}",
            )
        verdicts[row.id] = _contract_codes(_errors_from(probe.messages[before:], source), topic)
    return verdicts


def by_store(probe: Probe, db: Path, rows: list[ConsumeRow], **topic_params: str) -> dict[str, Verdict]:
    verdicts = {}
    for row in rows:
        topic = topic_for(row.event_type, row.payload, **topic_params)
        digest = hashlib.sha256(topic.encode() + b"\0" + row.payload).hexdigest()
        probe.send_raw(topic, row.payload)

        def landed() -> Verdict | None:
            conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
            try:
                if conn.execute("SELECT count(*) FROM events WHERE payload = ?", (row.payload,)).fetchone()[0]:
                    return []
                hit = conn.execute("SELECT code FROM rejected WHERE digest = ?", (digest,)).fetchone()
                return [hit[0]] if hit else None
            finally:
                conn.close()

        verdicts[row.id] = wait_until(lambda: (v := landed()) is not None and (v or ["accepted"]), 15, row.id)
        if verdicts[row.id] == ["accepted"]:
            verdicts[row.id] = []
    return verdicts


def mismatches(rows: list[ConsumeRow], verdicts: dict[str, Verdict]) -> list[str]:
    out = []
    for row in rows:
        want = [] if row.expect is None else [row.expect]
        if verdicts[row.id] != want:
            out.append(f"{row.id}: expected {want or 'accepted'}, got {verdicts[row.id] or 'accepted'}")
    return out
