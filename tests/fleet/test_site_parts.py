"""`fgc_site up --part`, as each container of the compose profile `site` runs it: the broker's part takes a
rig added by another container (`add-rig` in site-postgres writes the users on the shared volume) on the
SIGHUP docs/fleet.md tells the site engineer to send, and keeps running."""

from __future__ import annotations

import shutil
import signal
import ssl
import subprocess
import sys

import pytest

from fgc_site.central_broker import CentralBroker
from fgc_site.config import SiteSettings
from tests.harness.broker import REPO, free_port, listening
from tests.harness.bus_probe import RawClient
from tests.harness.procs import stop_process
from tests.harness.wait import wait_until

from .conftest import site_missing, site_root

pytestmark = pytest.mark.integration


def logs_in(port: int, ca: str, user: str, password: str) -> bool:
    """True when the central broker's TLS listener accepts user/password (CONNACK success)."""
    tls = {"ca_certs": ca, "cert_reqs": ssl.CERT_REQUIRED}
    c = RawClient("localhost", port, user, password, client_id=f"check-{user}", tls=tls).connect()
    try:
        return c.accepted
    finally:
        c.close()


@pytest.mark.timeout(120)
def test_the_broker_part_rereads_a_rig_added_by_another_container_on_sighup():
    reason = site_missing()
    if reason:
        pytest.skip(reason)
    root = site_root()
    port, tls_port = free_port(), free_port()
    config = root / "site.toml"
    config.write_text(f'[site]\ndir = "{root}"\n\n[site.mosquitto]\nport = {port}\ntls_port = {tls_port}\n')
    log = open(root / "up.log", "wb")
    up = subprocess.Popen(
        [sys.executable, "-m", "fgc_site", "up", "--part", "mosquitto", "--config", str(config)],
        cwd=REPO,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    log.close()
    try:
        wait_until(lambda: listening("127.0.0.1", tls_port) or up.poll() is not None, 30, "the broker part up")
        assert up.poll() is None, (root / "up.log").read_text()
        # what `add-rig` does in the site-postgres container: the users and rules on the shared volume,
        # with no broker of its own to signal
        other = CentralBroker(SiteSettings(dir=str(root), mosquitto={"port": port, "tls_port": tls_port}))
        password = other.ensure_user("bridge_rigZ")
        other.write_access()
        ca = str(root / "tls" / "ca.crt")
        assert not logs_in(tls_port, ca, "bridge_rigZ", password), "the broker knew the new user before SIGHUP"
        up.send_signal(signal.SIGHUP)
        wait_until(lambda: logs_in(tls_port, ca, "bridge_rigZ", password), 20, "the new rig's bridge user let in")
        assert up.poll() is None, "SIGHUP ended `fgc_site up`:\n" + (root / "up.log").read_text()
        assert "rereads its users" in (root / "up.log").read_text()
    finally:
        stop_process(up)
        shutil.rmtree(root, ignore_errors=True)
    assert up.returncode == 0, up.returncode
