"""Fault scenarios: fake cameras shared by the module, one fresh rig a scenario, the table printed at the end."""

from __future__ import annotations

import pytest

from tests.harness.fake_cameras import start_fake_cameras

from .rig import FIRST_ADDR, SIZE, format_table

ROWS: list = []


@pytest.fixture(scope="session")
def cameras(tmp_path_factory):
    cams = start_fake_cameras(SIZE.cameras, first=FIRST_ADDR, logdir=tmp_path_factory.mktemp("fault-cameras"))
    yield cams
    cams.stop_all()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if ROWS:
        terminalreporter.write_sep("=", "fault scenarios: nothing lost, nothing doubled")
        terminalreporter.write_line(format_table(ROWS))
