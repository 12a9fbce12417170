"""The dashboard beyond loopback, as `python -m dashboard` (real processes, a real Mosquitto): without a
TLS pair it refuses to start (exit 2, saying why); with the test CA's pair (deploy/mosquitto/certs.sh,
as `make certs`) it serves HTTPS only — a client trusting that CA logs in and gets a Secure cookie,
plain HTTP on the same port gets no page, a client that does not trust the CA is refused — and the
login password it generated is nowhere in its log, only the file's path."""

from __future__ import annotations

import os
import ssl
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from fgc_common.provision import CERTS_SCRIPT
from tests.dashboard.conftest import write_config
from tests.harness.broker import Broker, free_port
from tests.harness.chromium import CHROMIUM, launch
from tests.harness.stack import Stack
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


@pytest.fixture(scope="module")
def broker(tmp_path_factory) -> Iterator[Broker]:
    b = Broker(tmp_path_factory.mktemp("tls-broker") / "mosquitto").start()
    yield b
    b.stop()


@pytest.fixture(scope="module")
def ca(tmp_path_factory) -> Path:
    where = tmp_path_factory.mktemp("tls")
    subprocess.run(["bash", str(CERTS_SCRIPT), "server", str(where), "localhost", "127.0.0.1"], check=True)
    return where


def trusting(ca: Path) -> ssl.SSLContext:
    """A client context that trusts the test CA and nothing else (and checks the host name)."""
    return ssl.create_default_context(cafile=str(ca / "ca.crt"))


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("FGC_CONFIG", None)
    return env


def test_beyond_loopback_without_tls_it_refuses_to_start_with_exit_2(broker, tmp_path):
    empty = tmp_path / "no-certs"
    # where `make certs` would have put the pair: nothing there
    cfg = write_config(
        tmp_path, broker, dashboard={"host": "0.0.0.0", "port": free_port()}, mosquitto={"tls_dir": str(empty)}
    )
    out = subprocess.run(
        [sys.executable, "-m", "dashboard", "--config", str(cfg)],
        capture_output=True,
        text=True,
        timeout=60,
        env=_env(),
    )
    text = out.stdout + out.stderr
    assert out.returncode == 2, text
    assert "serves only HTTPS" in text and "make certs" in text and str(empty / "server.crt") in text


@dataclass
class Served:
    url: str
    ca: Path
    password_file: Path
    log: Path


@pytest.fixture(scope="module")
def served(broker, ca, tmp_path_factory) -> Iterator[Served]:
    tmp = tmp_path_factory.mktemp("tls-dashboard")
    port = free_port()
    password_file = tmp / "run" / "credentials" / "dashboard_login.password"
    dashboard = {
        "host": "0.0.0.0",
        "port": port,
        "tls_cert": str(ca / "server.crt"),
        "tls_key": str(ca / "server.key"),
        "login_password_file": str(password_file),
    }
    cfg = write_config(tmp, broker, dashboard=dashboard)
    stack = Stack(cfg, tmp / "logs", _env())
    url = f"https://127.0.0.1:{port}"
    try:
        stack.start("dashboard", command=[sys.executable, "-m", "dashboard", "--config", str(cfg)])

        def up() -> bool:
            try:
                return (
                    httpx.get(url + "/login", verify=trusting(ca), timeout=2).status_code == 200
                )  # no store here: /healthz is 503
            except httpx.HTTPError:
                return False

        wait_until(up, 30, f"the dashboard at {url}; log:\n{stack.log('dashboard')[-2000:]}")
        yield Served(url, ca, password_file, tmp / "logs" / "dashboard.log")
    finally:
        stack.stop_all()


def test_a_client_trusting_the_ca_logs_in_over_https_and_gets_a_secure_cookie(served):
    password = served.password_file.read_text().strip()
    with httpx.Client(base_url=served.url, verify=trusting(served.ca), timeout=10) as c:
        assert c.get("/api/state").status_code == 401  # beyond loopback: every read needs the login
        r = c.post("/api/login", json={"password": password}, headers={"Origin": served.url})
        assert r.status_code == 200, r.text
        cookie = r.headers["set-cookie"].lower()
        assert "secure" in cookie and "httponly" in cookie and "samesite=strict" in cookie
        assert c.get("/api/state").status_code == 200
        assert c.get("/").headers["strict-transport-security"].startswith("max-age=")
        assert c.post("/api/logout").status_code == 200


def test_plain_http_on_the_https_port_gets_no_page(served):
    plain = served.url.replace("https://", "http://")
    try:
        r = httpx.get(plain + "/login", timeout=5)
    except httpx.HTTPError:
        return  # the TLS server drops a plain-HTTP request: nothing crossed in clear
    assert r.status_code >= 400 and "password" not in r.text, r.text[:300]


def test_a_client_that_does_not_trust_the_ca_is_refused(served, tmp_path):
    with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):
        httpx.get(served.url + "/login", timeout=5)  # the system's CAs never signed the test CA
    assert httpx.get(served.url + "/login", verify=trusting(served.ca), timeout=5).status_code == 200


def test_the_generated_password_is_never_logged_only_its_path(served):
    password = served.password_file.read_text().strip()
    assert len(password) >= 40
    text = served.log.read_text()
    assert str(served.password_file) in text  # where the operator finds it
    assert password not in text and password[:16] not in text


def chromium_home(where: Path, ca: Path | None) -> Path:
    """A HOME whose NSS database (what Chromium on Linux trusts) holds the test CA, or nothing."""
    nssdb = where / ".pki" / "nssdb"
    nssdb.mkdir(parents=True)
    subprocess.run(["certutil", "-d", f"sql:{nssdb}", "-N", "--empty-password"], check=True)
    if ca is not None:
        cmd = ["certutil", "-d", f"sql:{nssdb}", "-A", "-t", "C,,", "-n", "fgc-test-ca", "-i", str(ca / "ca.crt")]
        subprocess.run(cmd, check=True)
    return where


def test_chromium_trusting_the_test_ca_logs_in_over_https_and_one_that_does_not_is_stopped(served, tmp_path):
    for tool in (CHROMIUM, "/usr/bin/certutil"):
        if not Path(tool).exists():
            pytest.fail(f"{tool} is not installed (make setup installs chromium and libnss3-tools)")
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import sync_playwright  # never `playwright install`: Debian's chromium

    url = served.url.replace("127.0.0.1", "localhost")  # a name in the test server certificate
    password = served.password_file.read_text().strip()
    with sync_playwright() as p:
        env = {**os.environ, "HOME": str(chromium_home(tmp_path / "trusting", served.ca))}
        browser = launch(p, env)
        try:
            page = browser.new_page()
            page.goto(url + "/login?next=/controls")  # no certificate error: the CA is trusted
            page.fill("#password", password)
            page.click("#login-submit")
            page.wait_for_url(url + "/controls")
            cookies = page.context.cookies(url)
            assert cookies and all(c["secure"] for c in cookies), cookies
            assert page.evaluate("() => window.isSecureContext")
        finally:
            browser.close()
        env = {**os.environ, "HOME": str(chromium_home(tmp_path / "untrusting", None))}
        browser = launch(p, env)
        try:
            with pytest.raises(PlaywrightError, match="ERR_CERT_AUTHORITY_INVALID"):
                browser.new_page().goto(url + "/login")
        finally:
            browser.close()
