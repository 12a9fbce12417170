"""`make test-compose-site`: the compose profile `site` built and run for real, then used from the host as a
rig would use it (docs/fleet.md "The site in containers").

Builds the fgc/site image, starts its three containers (PostgreSQL, SeaweedFS, the central Mosquitto) on
config/site.toml's ports and waits for their health checks; adds a rig in the site-postgres container and
sends the site-broker the SIGHUP the docs name; then, with nothing but the rig's bundle (the volume's
rigs/<rig>/): the bridge user logs in over TLS and may publish under its own rig only (MQTT 5 reason codes),
the rig's PostgreSQL role connects with TLS verified against the site's CA, its S3 identity PUTs with
ChecksumSHA256 under its own prefix, is refused another rig's prefix and an overwrite (If-None-Match). Tears
everything down (containers, volume, image) and prints the figures.
"""

from __future__ import annotations

import base64
import hashlib
import ssl
import sys
import time
from pathlib import Path

import boto3
import psycopg
from botocore.config import Config
from botocore.exceptions import ClientError

from fgc_site.config import SiteSettings, load_site
from tests.compose.stack import COMPOSE_FILE, REPO, CheckFailed, Project, docker, report, wait_for
from tests.harness.bus_probe import RawClient

RIG = "rigA"
OTHER = "rigB"
PARTS = ("site-postgres", "site-seaweedfs", "site-broker")


def log(msg: str) -> None:
    print(f"[test-compose-site] {msg}", flush=True)


# MQTT 5 PUBACK reason codes
PUBACK_NAMES = {0x00: "Success", 0x10: "No matching subscribers", 0x87: "Not authorized"}


def bridge_acks(settings: SiteSettings, bundle: Path) -> dict[str, str]:
    """topic -> the PUBACK reason code the central broker gave the rig's bridge user (MQTT 5 says a refusal)."""
    c = RawClient(
        "localhost",
        settings.mosquitto.tls_port,
        f"bridge_{RIG}",
        (bundle / "bridge.password").read_text().strip(),
        client_id=f"site-check-{RIG}",
        tls={"ca_certs": str(bundle / "ca.crt"), "cert_reqs": ssl.CERT_REQUIRED},
    ).connect()
    try:
        if not c.accepted:
            raise CheckFailed(f"the bridge user of {RIG} was refused: {c.connack}")
        topics = (f"fgc/{RIG}/error", f"fgc/{OTHER}/error")
        codes = {t: c.publish(t, b"{}") for t in topics}
        return {t: PUBACK_NAMES.get(code, f"reason code {code:#x}") for t, code in codes.items()}
    finally:
        c.close()


def check_postgres(settings: SiteSettings, bundle: Path) -> str:
    with psycopg.connect(
        host="localhost",
        port=settings.postgres.port,
        dbname="fgc",
        user=f"rig_{RIG.lower()}",
        password=(bundle / "postgres.password").read_text().strip(),
        sslmode="verify-full",
        sslrootcert=str(bundle / "ca.crt"),
        connect_timeout=10,
    ) as conn:
        row = conn.execute("SELECT current_user, ssl FROM pg_stat_ssl WHERE pid = pg_backend_pid()").fetchone()
    if row is None or not row[1]:
        raise CheckFailed(f"the rig's PostgreSQL session is not TLS: {row}")
    return f"{row[0]} over TLS (verify-full)"


def check_s3(settings: SiteSettings, bundle: Path) -> str:
    s3 = boto3.client(
        "s3",
        endpoint_url=f"https://localhost:{settings.seaweedfs.s3_https_port}",
        aws_access_key_id=(bundle / "s3.access_key").read_text().strip(),
        aws_secret_access_key=(bundle / "s3.secret_key").read_text().strip(),
        region_name="us-east-1",
        verify=str(bundle / "ca.crt"),
        config=Config(s3={"addressing_style": "path"}, retries={"max_attempts": 2}),
    )
    body = b"site-check " + str(time.time()).encode()
    sha = base64.b64encode(hashlib.sha256(body).digest()).decode()
    key = f"{RIG}/cam0/1.jxl"
    s3.put_object(Bucket="fgc", Key=key, Body=body, ChecksumSHA256=sha, IfNoneMatch="*")
    if s3.get_object(Bucket="fgc", Key=key)["Body"].read() != body:
        raise CheckFailed("the object read back differs")
    refused = []
    for what, args in (
        ("another rig's prefix", {"Key": f"{OTHER}/cam0/1.jxl", "Body": body}),
        ("an overwrite", {"Key": key, "Body": b"other bytes", "IfNoneMatch": "*"}),
    ):
        try:
            s3.put_object(Bucket="fgc", **args)
        except ClientError as exc:
            refused.append(f"{what}: {exc.response['Error']['Code']}")
            continue
        raise CheckFailed(f"the rig's S3 identity was allowed {what}")
    return "own prefix PUT+GET; refused " + ", ".join(refused)


def main() -> int:
    settings = load_site(REPO / "config" / "site.toml")
    project = Project("fgc-site-check", {"FGC_IMAGE_TAG": "site-check"}, [COMPOSE_FILE], profiles=("site",))
    figures: dict[str, str] = {}
    started = time.monotonic()
    ok = False
    try:
        project.run("down", "-v", "--remove-orphans", timeout=120)  # leftovers of an interrupted run
        log("build fgc/site ...")
        t = time.monotonic()
        project.run("build", "site-postgres", timeout=1800)
        figures["build fgc/site"] = f"{time.monotonic() - t:.0f} s"
        log("up --wait (profile site) ...")
        t = time.monotonic()
        project.run("up", "-d", "--wait", "--wait-timeout", "300", *PARTS, timeout=360)
        figures["up to healthy"] = f"{time.monotonic() - t:.0f} s"
        out = project.run("exec", "-T", "site-postgres", "python", "-m", "fgc_site", "add-rig", RIG, timeout=120)
        log(out.strip().splitlines()[0] if out.strip() else "add-rig said nothing")
        project.run("kill", "-s", "HUP", "site-broker", timeout=60)
        bundle = project.volume_path("site-data") / "rigs" / RIG
        acks = wait_for(
            "the site-broker to take the new rig's bridge user after SIGHUP",
            lambda: _try(lambda: bridge_acks(settings, bundle)),
            60,
            every=2,
        )
        if acks[f"fgc/{RIG}/error"] not in ("Success", "No matching subscribers"):
            raise CheckFailed(f"the rig may not publish under its own rig: {acks}")
        if acks[f"fgc/{OTHER}/error"] != "Not authorized":
            raise CheckFailed(f"the rig's bridge user may publish under another rig: {acks}")
        figures["central broker (TLS)"] = f"own rig {acks[f'fgc/{RIG}/error']}, other rig Not authorized"
        health = project.health()
        if any(health.get(f"{p}-1") != "healthy" for p in PARTS):
            raise CheckFailed(f"not every site container is healthy after the SIGHUP: {health}")
        figures["PostgreSQL"] = check_postgres(settings, bundle)
        figures["S3 (TLS)"] = check_s3(settings, bundle)
        ok = True
    except CheckFailed as exc:
        log(f"FAILED: {exc}")
        for service in PARTS:
            print(project.logs(service, 25))
    finally:
        try:
            project.run("down", "-v", "--remove-orphans", "--timeout", "20", timeout=180)
        except CheckFailed as exc:
            log(f"teardown: {exc}")
            ok = False
        docker("image", "rm", "fgc/site:site-check", check=False)
    return report("test-compose-site", figures, started, ok)


def _try(fn):
    """fn()'s value, or None while the broker still refuses (its SIGHUP not yet handled)."""
    try:
        return fn()
    except (CheckFailed, OSError, ssl.SSLError):
        return None


if __name__ == "__main__":
    sys.exit(main())
