"""The images link: single-part PUTs with the object's sha256 as checksum, never overwriting.

Every object is PUT with ChecksumSHA256 (the store refuses bytes that do not hash to it: BadDigest)
and If-None-Match: * (the store refuses to replace an existing key: 412). After a 412 the object the
store holds is asked for its checksum: the same sha256 means an earlier PUT landed and its answer
was lost (done); another one is a conflict, reported and left alone.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import boto3
from botocore.config import Config
from botocore.exceptions import BotoCoreError, ClientError, ConnectionError, HTTPClientError

from fgc_common.config import ConfigError
from fgc_common.site_registry import PARTS_BY_NAME

from .config import S3Link
from .core import checksum_b64, existing_matches

log = logging.getLogger("fgc.uplink.s3_link")


class LinkDown(Exception):
    """The store could not be reached or answered with a server error: retry later."""


@dataclass(frozen=True)
class PutResult:
    outcome: str  # done | existed | conflict | bad_digest | refused
    detail: str = ""


def _read(path: str, what: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError as exc:
        raise ConfigError(f"[uplink.s3] {what} {path!r}: {exc}") from None


class S3Uplink:
    def __init__(self, settings: S3Link, ca_file: str):
        self.s = settings
        self.ca_file = ca_file
        self._client = None

    def client(self):
        if self._client is None:
            s = self.s
            if not s.endpoint:
                raise ConfigError("[uplink.s3] endpoint is empty")
            self._client = boto3.client(
                "s3",
                endpoint_url=s.endpoint,
                aws_access_key_id=_read(s.access_key_file, "access_key_file"),
                aws_secret_access_key=_read(s.secret_key_file, "secret_key_file"),
                region_name="us-east-1",
                verify=self.ca_file or True,
                config=Config(
                    # botocore would add its own CRC32 trailer (aws-chunked) to every PUT: only ours
                    request_checksum_calculation="when_required",
                    response_checksum_validation="when_required",
                    s3={"addressing_style": "path"},
                    connect_timeout=s.timeout_s,
                    read_timeout=s.timeout_s,
                    retries={"max_attempts": 1},  # the uplink's own backoff retries, and counts
                    tcp_keepalive=True,
                ),
            )
        return self._client

    def probe(self) -> None:
        """One cheap request that needs the link and our rights: connecting counts only once it answers."""
        try:
            self.client().list_objects_v2(Bucket=self.s.bucket, Prefix="", MaxKeys=1)
        except ClientError as exc:
            code = exc.response.get("Error", {}).get("Code", "")
            if code in ("AccessDenied",):  # listing the bucket root is not ours: the link is up all the same
                return
            if exc.response.get("ResponseMetadata", {}).get("HTTPStatusCode", 0) >= 500:
                raise LinkDown(f"S3 {code}") from None
            raise
        except (BotoCoreError, ConnectionError, HTTPClientError, OSError) as exc:
            raise LinkDown(f"{type(exc).__name__}: {exc}") from None

    def put(self, key: str, body: bytes, sha256_hex: str, part: str) -> PutResult:
        c = self.client()
        try:
            c.put_object(
                Bucket=self.s.bucket,
                Key=key,
                Body=body,
                ChecksumSHA256=checksum_b64(sha256_hex),
                IfNoneMatch="*",
                ContentType=PARTS_BY_NAME[part].content_type,
                Metadata={"sha256": sha256_hex},
            )
            return PutResult("done")
        except ClientError as exc:
            err = exc.response.get("Error", {})
            status = exc.response.get("ResponseMetadata", {}).get("HTTPStatusCode", 0)
            code = str(err.get("Code", ""))
            if status == 412 or code == "PreconditionFailed":
                return self._existing(key, sha256_hex)
            if code in ("BadDigest", "InvalidDigest", "XAmzContentSHA256Mismatch"):
                return PutResult("bad_digest", f"{code}: {err.get('Message', '')}")
            if status >= 500 or status in (408, 429) or code in ("SlowDown", "RequestTimeout"):
                raise LinkDown(f"S3 {status} {code}") from None
            return PutResult("refused", f"{status} {code}: {err.get('Message', '')}")
        except (BotoCoreError, ConnectionError, HTTPClientError, OSError) as exc:
            raise LinkDown(f"{type(exc).__name__}: {exc}") from None

    def _existing(self, key: str, sha256_hex: str) -> PutResult:
        try:
            head = self.client().head_object(Bucket=self.s.bucket, Key=key, ChecksumMode="ENABLED")
        except ClientError as exc:
            status = exc.response.get("ResponseMetadata", {}).get("HTTPStatusCode", 0)
            if status >= 500:
                raise LinkDown(f"S3 HEAD {status}") from None
            return PutResult("refused", f"HEAD {status} after 412")
        except (BotoCoreError, ConnectionError, HTTPClientError, OSError) as exc:
            raise LinkDown(f"{type(exc).__name__}: {exc}") from None
        if existing_matches(head, sha256_hex):
            return PutResult("existed")
        got = head.get("ChecksumSHA256") or (head.get("Metadata") or {}).get("sha256", "?")
        return PutResult("conflict", f"the store holds {key} with checksum {got}")
