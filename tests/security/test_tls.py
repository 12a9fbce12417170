"""The TLS listener for remote operators: the test CA's clients get in (and receive events), clients
with no or another CA do not, client certificates when required; the password listener is loopback
only (checked from another network namespace over a veth pair)."""

from __future__ import annotations

import json
import os
import shutil
import socket
import ssl
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from fgc_common import provision
from fgc_common.bus import Bus, BusOptions, tls_context
from fgc_common.config import BrokerSettings
from fgc_common.provision import CERTS_SCRIPT
from tests.harness.broker import REPO, Broker, free_port, wait_port
from tests.harness.bus_probe import Probe

from .helpers import NOT_AUTHORIZED, Client, tls_args

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def make_ca(where: Path, *hosts: str) -> Path:
    subprocess.run(["bash", str(CERTS_SCRIPT), "server", str(where), *hosts], check=True, capture_output=True)
    return where


@pytest.fixture
def tls_broker(tmp_path):
    b = Broker(tmp_path / "mq", tls_port=free_port()).start()
    yield b
    b.stop()


def test_a_client_trusting_the_test_ca_connects_over_tls_and_receives_events(tls_broker):
    b = tls_broker
    probe = Probe(b.host, b.port)
    settings = b.client_settings("viewer", host="localhost", port=b.tls_port, tls_ca=str(b.tls_ca))
    bus = Bus(settings, "rig1", "viewer", options=BusOptions(announce=False))
    got: list = []
    arrived = threading.Event()
    bus.subscribe_event("fgc.service.status.v1", lambda ev: (got.append(ev), arrived.set()), service="scheduler")
    # a retained status first (it arrives once the subscription stands), then a live one
    status = {
        "service": "scheduler",
        "state": "online",
        "version": "t",
        "config_digest": "",
        "pid": 1,
        "host": "h",
        "started_at": "2026-01-01T00:00:00.000Z",
    }
    env = probe.send("fgc/rig1/scheduler/status", "fgc.service.status.v1", status)  # on the password listener
    probe.send_raw("fgc/rig1/scheduler/status", json.dumps(env), retain=True)
    bus.start(wait_s=10)
    try:
        assert bus.connected.is_set(), "no TLS connection with the test CA"
        assert arrived.wait(10) and got[0].retained and got[0].data["state"] == "online"
        probe.send("fgc/rig1/scheduler/status", "fgc.service.status.v1", {**status, "state": "offline"})
        probe.wait_for(lambda _: len(got) == 2, what="the live event over TLS")
        assert not got[1].retained and got[1].data["state"] == "offline"
        assert ("viewer", "viewer") in b.logins()
    finally:
        bus.stop()
        probe.close()


def test_no_ca_or_another_ca_is_refused(tls_broker, tmp_path, caplog):
    b = tls_broker
    other = make_ca(tmp_path / "other", "localhost", "127.0.0.1")
    for ca in (None, str(other / "ca.crt")):  # None: the system's CAs, which never signed the test CA
        c = Client("localhost", b.tls_port, "viewer", b.password("viewer"), tls=tls_args(ca))
        with pytest.raises(ssl.SSLCertVerificationError):
            c.connect()
    # the bus with the wrong CA never counts as connected, and says why
    settings = b.client_settings("viewer", host="localhost", port=b.tls_port, tls_ca=str(other / "ca.crt"))
    bus = Bus(settings, "rig1", "viewer", options=BusOptions(announce=False))
    bus.start(wait_s=3)
    bus.stop()
    assert not bus.connected.is_set()
    # a plain MQTT client on the TLS port gets nothing either
    plain = Client("127.0.0.1", b.tls_port, "viewer", b.password("viewer"))
    with pytest.raises((OSError, AssertionError)):
        plain.connect(timeout=3)
        assert plain.accepted
    assert ("viewer", "viewer") not in b.logins()


def test_a_refused_handshake_closes_its_socket(tls_broker):
    """paho 2.2 drops the socket of a refused TLS handshake unclosed; the bus's and the probes' contexts
    (fgc_common.bus.tls_context) close it themselves, so a client retrying with the wrong CA leaks none."""
    raw = socket.create_connection(("localhost", tls_broker.tls_port), timeout=10)
    tls = tls_context(None).wrap_socket(raw, server_hostname="localhost", do_handshake_on_connect=False)
    with pytest.raises(ssl.SSLCertVerificationError):  # the system's CAs never signed the test CA
        tls.do_handshake()
    assert tls.fileno() == -1, "the refused socket is still open"


def test_required_client_certificates_name_the_user(tmp_path):
    """With require_certificate the certificate is the login: its CN is the broker user (no password),
    and only a person's name gets anything (the TLS listener's ACL has no service in it)."""
    tls = make_ca(tmp_path / "tls", "localhost", "127.0.0.1")
    for name in ("operator", "scheduler"):  # scheduler: minted by hand, as a stolen CA key would
        subprocess.run(["bash", str(CERTS_SCRIPT), "client", str(tls), name], check=True, capture_output=True)
    assert oct((tls / "clients" / "operator.key").stat().st_mode & 0o777) == "0o600"
    b = Broker(tmp_path / "mq", tls_port=free_port(), tls_files=tls, require_certificate=True).start()
    try:
        args = tls_args(str(tls / "ca.crt"))
        without = Client("localhost", b.tls_port, "operator", b.password("operator"), tls=args)
        with pytest.raises((ssl.SSLError, OSError, AssertionError)):
            without.connect(timeout=3)
            assert without.accepted  # some TLS stacks report the refusal only after the handshake

        def cert(name: str) -> dict:
            return tls_args(str(tls / "ca.crt"), str(tls / f"clients/{name}.crt"), str(tls / f"clients/{name}.key"))

        ok = Client("localhost", b.tls_port, "operator", None, tls=cert("operator")).connect()
        assert ok.accepted
        assert ok.publish("fgc/rig1/control/set", b"{}") != NOT_AUTHORIZED  # as the operator
        ok.close()
        # the CN is the user, whatever user name the client claims
        claim = Client("localhost", b.tls_port, "scheduler", "x", tls=cert("operator")).connect()
        assert claim.accepted and claim.publish("fgc/rig1/motor/cmd", b"{}") == NOT_AUTHORIZED
        claim.close()
        # a certificate named like a service gets in but may do nothing: no ACL block on this listener
        svc = Client("localhost", b.tls_port, "scheduler", None, tls=cert("scheduler")).connect()
        if svc.accepted:
            assert svc.publish("fgc/rig1/motor/cmd", b"{}") == NOT_AUTHORIZED
            assert svc.publish("fgc/rig1/scheduler/status", b"{}") == NOT_AUTHORIZED
        svc.close()
    finally:
        b.stop()


def test_client_certificates_are_made_for_people_only(tmp_path, capfd):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[mosquitto]\ntls_dir = "{tmp_path / "tls"}"\noperators = ["operator", "alice"]\n')
    assert provision.main(["--config", str(cfg), "certs"]) == 0
    assert provision.main(["--config", str(cfg), "client-cert", "alice"]) == 0
    assert (tmp_path / "tls" / "clients" / "alice.crt").exists()
    for service in ("scheduler", "dashboard_control", "replay"):
        assert provision.main(["--config", str(cfg), "client-cert", service]) == 2
        assert not (tmp_path / "tls" / "clients" / f"{service}.crt").exists()
    assert "no operator or viewer" in capfd.readouterr().err


def start_shipped(tmp_path: Path, **mosquitto):
    """Mosquitto on exactly the files `make run` and fgc-broker.service write (fgc_common.provision),
    with its TLS listener on; returns (settings, broker, process)."""
    settings = provision.MosquittoSettings(
        dir=str(tmp_path / "mq"),
        tls_dir=str(tmp_path / "tls"),
        tls_port=free_port(),
        tls_hosts=["localhost"],
        **mosquitto,
    )
    broker = BrokerSettings(port=free_port(), credentials_dir=str(tmp_path / "credentials"))
    provision.write_auth_files(settings, broker)
    provision.certs(settings)
    conf = provision.write_conf(settings, broker)
    log = open(tmp_path / "mosquitto.log", "ab")
    proc = subprocess.Popen(["mosquitto", "-c", str(conf)], stdout=log, stderr=subprocess.STDOUT)
    log.close()
    wait_port("127.0.0.1", broker.port)
    wait_port("127.0.0.1", settings.tls_port)
    return settings, broker, proc


@pytest.fixture
def shipped_broker(tmp_path):
    settings, broker, proc = start_shipped(tmp_path)
    try:
        yield settings, broker
    finally:
        proc.terminate()
        proc.wait(10)


def test_a_revoked_client_certificate_is_refused(tmp_path):
    """[mosquitto] crl_file: a certificate the CA revoked gets no connection, the others still do."""
    tls = tmp_path / "tls"
    settings = provision.MosquittoSettings(tls_dir=str(tls), tls_hosts=["localhost"], operators=["operator", "alice"])
    provision.certs(settings)
    for name in ("operator", "alice"):
        provision.certs(settings, client=name)
    (tls / "index.txt").write_text("")
    (tls / "crlnumber").write_text("01\n")
    cnf = tls / "ca.cnf"
    cnf.write_text(
        "[ca]\ndefault_ca = fgc\n[fgc]\n"
        f"database = {tls}/index.txt\ncrlnumber = {tls}/crlnumber\ncertificate = {tls}/ca.crt\n"
        f"private_key = {tls}/ca.key\ndefault_md = sha256\ndefault_crl_days = 30\n"
    )
    ca = ["openssl", "ca", "-config", str(cnf), "-batch"]
    subprocess.run([*ca, "-revoke", str(tls / "clients/alice.crt")], check=True, capture_output=True)
    subprocess.run([*ca, "-gencrl", "-out", str(tls / "ca.crl")], check=True, capture_output=True)
    shipped, _, proc = start_shipped(
        tmp_path, require_certificate=True, crl_file=str(tls / "ca.crl"), operators=["operator", "alice"]
    )
    try:
        port = shipped.tls_port
        assert f"crlfile {tls / 'ca.crl'}" in (tmp_path / "mq/mosquitto.conf").read_text()

        def cert(name: str) -> dict:
            return tls_args(str(tls / "ca.crt"), str(tls / f"clients/{name}.crt"), str(tls / f"clients/{name}.key"))

        ok = Client("localhost", port, "operator", None, tls=cert("operator")).connect()
        assert ok.accepted
        ok.close()
        revoked = Client("localhost", port, "alice", None, tls=cert("alice"))
        with pytest.raises((ssl.SSLError, OSError, AssertionError)):
            revoked.connect(timeout=3)
            assert revoked.accepted
    finally:
        proc.terminate()
        proc.wait(10)


def test_a_service_password_is_refused_on_the_tls_listener(shipped_broker):
    """The TLS listener is the one a LAN reaches: people log in there, never a service, even with its
    right password (a password read off a rig's disk is no way in from the field network)."""
    settings, broker = shipped_broker
    ca = tls_args(str(Path(settings.tls_dir) / "ca.crt"))

    def password(user: str) -> str:
        return (Path(broker.credentials_dir) / f"{user}.password").read_text().strip()

    users = settings.rig_users()
    people = set(settings.remote_users())
    assert people == {"operator", "viewer"}
    refused, admitted = [], []
    for user in users:
        c = Client("localhost", settings.tls_port, user, password(user), tls=ca).connect()
        (admitted if c.accepted else refused).append(user)
        c.close()
        local = Client("127.0.0.1", broker.port, user, password(user)).connect()
        assert local.accepted, f"{user} refused on the loopback listener"
        local.close()
    assert set(admitted) == people, admitted
    assert {"scheduler", "motor_gateway", "dashboard_control", "replay", "encoder_worker_0"} <= set(refused)
    assert "ca.key" not in (Path(settings.dir) / "tls").iterdir().__repr__()  # the broker's copy: no CA key


NS = f"fgcacl{os.getpid() % 100000}"
HOST_IF, NS_IF = f"fa{os.getpid() % 100000}h", f"fa{os.getpid() % 100000}n"
HOST_IP, NS_IP = "10.213.77.1", "10.213.77.2"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


@pytest.fixture
def netns():
    """A network namespace joined to this host by a veth pair: a machine on the rig's LAN."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 to make a network namespace")
    _ip("netns", "add", NS)
    try:
        _ip("link", "add", HOST_IF, "type", "veth", "peer", "name", NS_IF)
        _ip("link", "set", NS_IF, "netns", NS)
        _ip("addr", "add", f"{HOST_IP}/30", "dev", HOST_IF)
        _ip("link", "set", HOST_IF, "up")
        _ip("-n", NS, "addr", "add", f"{NS_IP}/30", "dev", NS_IF)
        _ip("-n", NS, "link", "set", NS_IF, "up")
        _ip("-n", NS, "link", "set", "lo", "up")
        yield NS
    finally:
        subprocess.run(["ip", "link", "del", HOST_IF], capture_output=True)
        subprocess.run(["ip", "netns", "del", NS], capture_output=True)


# run inside the test's network namespace: is the plain listener reachable, does TLS let us in
REMOTE = """
import json, ssl, sys, socket
sys.path.insert(0, sys.argv[6])
from tests.harness.bus_probe import RawClient
host, plain, tls_port, ca, password = sys.argv[1:6]
out = {}
try:
    socket.create_connection((host, int(plain)), timeout=3).close()
    out["plain"] = "connected"
except OSError as exc:
    out["plain"] = type(exc).__name__
c = RawClient(host, int(tls_port), "operator", password, tls={"ca_certs": ca, "cert_reqs": ssl.CERT_REQUIRED})
c.connect(5)
out["tls_connack"] = [c.connack.value] if c.connack is not None else []
c.close()
print(json.dumps(out))
"""


def test_the_password_listener_is_not_reachable_from_the_network_but_tls_is(netns, tmp_path):
    import json

    tls = make_ca(tmp_path / "tls", "localhost", "127.0.0.1", HOST_IP)
    b = Broker(tmp_path / "mq", tls_port=free_port(), tls_bind="0.0.0.0", tls_files=tls).start()
    try:
        res = subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                netns,
                sys.executable,
                "-c",
                REMOTE,
                HOST_IP,
                str(b.port),
                str(b.tls_port),
                str(tls / "ca.crt"),
                b.password("operator"),
                str(REPO),
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert res.returncode == 0, res.stderr
        out = json.loads(res.stdout)
        assert out["plain"] == "ConnectionRefusedError"  # nothing listens there but on loopback
        assert out["tls_connack"] == [0]  # a remote operator gets in over TLS, with a password
        assert ("operator", "operator") in b.logins()
    finally:
        b.stop()


def test_the_broker_health_check_keeps_its_password_off_the_command_line(shipped_broker, tmp_path):
    """deploy/docker/broker-health.sh runs every few seconds: its password must not be in any argv
    (every process on the host reads /proc/<pid>/cmdline), and the check must still log in for real."""
    _, broker = shipped_broker
    password_file = Path(broker.credentials_dir) / "viewer.password"
    shim = tmp_path / "bin"
    shim.mkdir()
    real = shutil.which("mosquitto_sub")
    (shim / "mosquitto_sub").write_text(f'#!/bin/sh\nprintf "%s\\n" "$@" > {tmp_path}/argv\nexec {real} "$@"\n')
    (shim / "mosquitto_sub").chmod(0o755)
    env = {
        **os.environ,
        "PATH": f"{shim}:{os.environ['PATH']}",
        "FGC_BROKER__PORT": str(broker.port),
        "FGC_BROKER_HEALTH_USER": "viewer",
        "FGC_BROKER_HEALTH_PASSWORD_FILE": str(password_file),
    }
    res = subprocess.run(
        ["bash", str(REPO / "deploy/docker/broker-health.sh")], env=env, capture_output=True, timeout=30
    )
    assert res.returncode == 0, res.stderr  # it logged in and got its SUBACK
    argv = (tmp_path / "argv").read_text()
    assert "viewer" in argv and password_file.read_text().strip() not in argv, argv
    wrong = {**env, "FGC_BROKER_HEALTH_PASSWORD_FILE": str(tmp_path / "wrong")}
    (tmp_path / "wrong").write_text("not-the-password\n")
    assert (
        subprocess.run(
            ["bash", str(REPO / "deploy/docker/broker-health.sh")], env=wrong, capture_output=True, timeout=30
        ).returncode
        != 0
    )
