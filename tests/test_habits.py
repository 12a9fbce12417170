"""The test habits, enforced: one wait helper (no hand-written polling loops, no sleep as
synchronisation), one MQTT client (the probe), and only fgc_common.bus talks to paho in services."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"
WAIT_HELPER = TESTS / "fixtures" / "wait.py"


def _lines(root: Path):
    for path in sorted(root.rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            yield path, n, line


def test_a_sleep_in_a_test_is_the_thing_under_test_and_says_so():
    bad = [
        f"{p.relative_to(REPO)}:{n}: {line.strip()}"
        for p, n, line in _lines(TESTS)
        if p != WAIT_HELPER and re.match(r"\s*time\.sleep\(", line) and "#" not in line
    ]
    assert not bad, "wait for evidence with tests/fixtures/wait.py instead (or say why the sleep is the test):\n" + (
        "\n".join(bad)
    )


def test_no_hand_written_polling_loops():
    loop = re.compile(r"while .*(time\.monotonic\(\)|deadline)")
    bad = [
        f"{p.relative_to(REPO)}:{n}: {line.strip()}"
        for p, n, line in _lines(TESTS)
        if p not in (WAIT_HELPER, Path(__file__)) and loop.search(line)
    ]
    assert not bad, "use tests/fixtures/wait.py wait_until:\n" + "\n".join(bad)


def test_one_mqtt_client_in_the_tests_and_one_module_on_paho_in_the_services():
    allowed = {
        TESTS / "fixtures" / "bus_probe.py",  # the probe
        TESTS / "fgc_common" / "test_fakebus.py",  # compares the bus's topic matching with paho's
        REPO / "services" / "fgc_common" / "bus.py",
    }
    bad = [
        f"{p.relative_to(REPO)}:{n}"
        for root in (TESTS, REPO / "services")
        for p, n, line in _lines(root)
        if p not in allowed and re.match(r"\s*(import paho|from paho)", line)
    ]
    assert not bad, "paho outside the probe and fgc_common.bus:\n" + "\n".join(bad)
