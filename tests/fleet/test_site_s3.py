"""The site's S3 store for real (SeaweedFS behind HTTPS with the site's CA): a PUT carries the sha256 and
never replaces an object, each rig's identity is held to its own prefix, and an object survives the
loss of a volume server (the fault scenarios kill one for good: this one restarts it)."""

from __future__ import annotations

import hashlib

import pytest
from botocore.exceptions import ClientError

from fgc_site.seaweed import s3_client
from uplink.config import S3Link
from uplink.s3_link import S3Uplink

pytestmark = pytest.mark.integration


def link(site, rig: str) -> tuple[S3Uplink, object]:
    b = site.add_rig(rig)
    s = S3Link(endpoint=site.weed.https_endpoint, bucket=site.settings.seaweedfs.bucket,
               access_key_file=str(b.file("s3.access_key")), secret_key_file=str(b.file("s3.secret_key")))  # fmt: skip
    return S3Uplink(s, str(b.file("ca.crt"))), b


def sha(body: bytes) -> str:
    return hashlib.sha256(body).hexdigest()


def test_a_put_is_checksummed_and_never_replaces_an_object(site):
    up, _ = link(site, "rigP")
    key, body = "rigP/cam0/1.jxl", b"the image"
    assert up.put(key, body, sha(body), "jxl").outcome == "done"
    assert up.put(key, body, sha(body), "jxl").outcome == "existed"  # a retry after a lost answer: done
    other = b"another image"
    assert up.put(key, other, sha(other), "jxl").outcome == "conflict"  # reported, never overwritten
    got = site.weed.admin_client().get_object(Bucket=site.settings.seaweedfs.bucket, Key=key)["Body"].read()
    assert got == body
    wrong = up.put("rigP/cam0/2.jxl", b"changed on disk", sha(b"what the CamEvent says"), "jxl")
    assert wrong.outcome == "bad_digest"  # the store hashed the bytes and refused them
    with pytest.raises(ClientError):
        site.weed.admin_client().head_object(Bucket=site.settings.seaweedfs.bucket, Key="rigP/cam0/2.jxl")


def test_a_rig_identity_reaches_only_its_own_prefix(site):
    a, bundle = link(site, "rigQ")
    link(site, "rigR")
    body = b"x"
    assert a.put("rigR/cam0/1.jxl", body, sha(body), "jxl").outcome == "refused"
    site.weed.admin_client().put_object(Bucket=site.settings.seaweedfs.bucket, Key="rigR/cam0/9.jxl", Body=b"r")
    c = s3_client(site.weed.https_endpoint, bundle.read("s3.access_key"), bundle.read("s3.secret_key"),
                  str(bundle.file("ca.crt")))  # fmt: skip
    with pytest.raises(ClientError) as err:
        c.get_object(Bucket=site.settings.seaweedfs.bucket, Key="rigR/cam0/9.jxl")
    assert err.value.response["Error"]["Code"] == "AccessDenied"


def test_an_object_stays_readable_with_a_volume_server_down(site):
    up, _ = link(site, "rigV")
    bodies = {f"rigV/cam0/{i}.jxl": f"image {i}".encode() * 100 for i in range(6)}
    for key, body in bodies.items():
        assert up.put(key, body, sha(body), "jxl").outcome == "done"
    name = site.weed.volumes[-1]
    site.weed.kill(name)
    try:
        admin = site.weed.admin_client()
        for key, body in bodies.items():
            assert admin.get_object(Bucket=site.settings.seaweedfs.bucket, Key=key)["Body"].read() == body
    finally:
        site.weed.start_volume(name)
