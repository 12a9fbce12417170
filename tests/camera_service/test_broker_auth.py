"""The camera-service against a Mosquitto that refuses anonymous clients: a password file
(mosquitto_passwd) with an ACL, and a TLS listener with a CA and server certificate made here with
openssl. Right credentials connect; a wrong or missing password and a wrong CA are refused and said so."""

from __future__ import annotations

import getpass
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.harness.broker import free_port, wait_port
from tests.harness.fake_cameras import camera_address
from tests.harness.procs import stop_process
from tests.harness.wait import wait_until

from .conftest import BINARY, RIG, camera_entry

pytestmark = pytest.mark.integration

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
STATUS_TOPIC = f"fgc/{RIG}/camera_service/status"
# what the camera-service may do on this rig's bus, and a read-all user for the test's own client
ACL = """user camera_service
topic write fgc/+/camera_service/status
topic write fgc/+/camera/+/frame
topic write fgc/+/camera/+/status
topic write fgc/+/error
topic read fgc/+/camera/cmd/trigger

user probe
topic read fgc/#
"""


def openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def make_ca(d: Path, name: str) -> None:
    openssl(
        "req",
        "-x509",
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
        "-keyout",
        f"{name}.key",
        "-out",
        f"{name}.crt",
        "-days",
        "2",
        "-subj",
        f"/CN={name}",
        cwd=d,
    )


@dataclass
class SecureBroker:
    dir: Path
    port: int
    tls_port: int
    proc: subprocess.Popen

    def receive(self, topic: str, timeout: float = 20.0) -> str:
        """The first message on topic, read as the probe user (the empty string on timeout)."""
        r = subprocess.run(
            [
                "mosquitto_sub",
                "-h",
                "127.0.0.1",
                "-p",
                str(self.port),
                "-u",
                "probe",
                "-P",
                "probe-pw",
                "-t",
                topic,
                "-C",
                "1",
                "-W",
                str(int(timeout)),
            ],
            capture_output=True,
            text=True,
            timeout=timeout + 10,
        )
        return r.stdout


@pytest.fixture
def secure_broker(tmp_path: Path):
    d = tmp_path / "secure-broker"
    d.mkdir()
    make_ca(d, "ca")
    make_ca(d, "other-ca")
    openssl(
        "req",
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=127.0.0.1",
        cwd=d,
    )
    (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")
    openssl(
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.crt",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.crt",
        "-days",
        "2",
        "-extfile",
        "san.ext",
        cwd=d,
    )
    subprocess.run(["mosquitto_passwd", "-c", "-b", str(d / "passwd"), "camera_service", "s3cret-cam"], check=True)
    subprocess.run(["mosquitto_passwd", "-b", str(d / "passwd"), "probe", "probe-pw"], check=True)
    (d / "acl").write_text(ACL)
    port, tls_port = free_port(), free_port()
    (d / "mosquitto.conf").write_text(
        f"per_listener_settings false\nallow_anonymous false\npassword_file {d}/passwd\nacl_file {d}/acl\n"
        f"persistence false\nuser {getpass.getuser()}\n"
        f"listener {port} 127.0.0.1\n"
        f"listener {tls_port} 127.0.0.1\ncafile {d}/ca.crt\ncertfile {d}/server.crt\nkeyfile {d}/server.key\n"
    )
    with open(d / "mosquitto.log", "ab") as log:  # the broker has its own copy of the descriptor
        proc = subprocess.Popen([MOSQUITTO, "-c", str(d / "mosquitto.conf")], stdout=log, stderr=subprocess.STDOUT)
    wait_port("127.0.0.1", port)
    wait_port("127.0.0.1", tls_port)
    yield SecureBroker(d, port, tls_port, proc)
    stop_process(proc)


@pytest.fixture
def start_camera_service(rig_config, stack, tmp_path):
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built")

    def start(broker: dict, name: str = "cam.toml"):
        # a camera address nothing answers on: the broker side is what these tests look at
        entry = camera_entry("cam0", camera_address(250), "Mono8", 64, 48)
        config = rig_config(name, broker=broker, camera_service={"cameras": [entry]})
        s = stack(config)
        s.start("camera_service", command=[str(BINARY), "--config", str(config)])
        return s

    return start


def wait_log(s, needle: str, timeout: float = 20.0) -> str:
    try:
        return wait_until(lambda: needle in s.log("camera_service") and s.log("camera_service"), timeout, needle)
    except AssertionError:
        raise AssertionError(f"{needle!r} not in the camera-service log:\n{s.log('camera_service')[-3000:]}") from None


@pytest.mark.timeout(60)
def test_password_file_connects_under_the_acl(secure_broker, start_camera_service, tmp_path):
    pw = tmp_path / "cam.password"
    pw.write_text("s3cret-cam\n")
    pw.chmod(0o600)
    s = start_camera_service({"host": "127.0.0.1", "port": secure_broker.port, "password_file": str(pw)})
    got = secure_broker.receive(STATUS_TOPIC)
    assert '"state":"online"' in got.replace(" ", ""), got  # published as camera_service, within its ACL
    assert "user=camera_service" in wait_log(s, "connected to")


@pytest.mark.timeout(60)
def test_credentials_dir_gives_the_password_by_user_name(secure_broker, start_camera_service, tmp_path):
    creds = tmp_path / "credentials"
    creds.mkdir()
    (creds / "camera_service.password").write_text("s3cret-cam")
    s = start_camera_service({"host": "127.0.0.1", "port": secure_broker.port, "credentials_dir": str(creds)})
    assert '"online"' in secure_broker.receive(STATUS_TOPIC)
    wait_log(s, "connected to")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("password", ["wrong", None])
def test_wrong_or_missing_password_is_refused_and_reported(secure_broker, start_camera_service, tmp_path, password):
    broker = {"host": "127.0.0.1", "port": secure_broker.port, "credentials_dir": str(tmp_path / "none")}
    if password is not None:
        broker["password"] = password
    s = start_camera_service(broker)
    text = wait_log(s, "refused the connection as user camera_service")
    assert "Not authorized" in text or "Bad User Name or Password" in text, text
    assert s.alive("camera_service"), "a refused connection is retried, not fatal"
    assert secure_broker.receive(STATUS_TOPIC, timeout=3) == ""  # nothing was published


@pytest.mark.timeout(60)
def test_tls_with_the_right_ca_connects(secure_broker, start_camera_service):
    s = start_camera_service(
        {
            "host": "127.0.0.1",
            "port": secure_broker.tls_port,
            "password": "s3cret-cam",
            "tls_ca": str(secure_broker.dir / "ca.crt"),
        }
    )
    assert '"online"' in secure_broker.receive(STATUS_TOPIC)
    assert "(TLS)" in wait_log(s, "connected to")


@pytest.mark.timeout(60)
def test_tls_with_the_wrong_ca_is_refused(secure_broker, start_camera_service):
    s = start_camera_service(
        {
            "host": "127.0.0.1",
            "port": secure_broker.tls_port,
            "password": "s3cret-cam",
            "tls_ca": str(secure_broker.dir / "other-ca.crt"),
        }
    )
    text = wait_log(s, "certificate verify failed")
    assert "connected to" not in text
    assert secure_broker.receive(STATUS_TOPIC, timeout=3) == ""
