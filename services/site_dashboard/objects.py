"""The site's S3 store (SeaweedFS), read with boto3: thumbnails as stored, .jxl decoded to PNG/JPEG on
the server through the rig dashboard's bounded image cache (dashboard.images.ImageCache)."""

from __future__ import annotations

import logging
from typing import Any

from botocore.exceptions import BotoCoreError, ClientError

from dashboard.images import ImageCache

log = logging.getLogger("fgc.site_dashboard.objects")

MAX_OBJECT_READ = 256 * 1024 * 1024  # a .jxl larger than this is not read into memory for a page


class ObjectMissing(Exception):
    """The store has no such object (not uploaded yet, or deleted), or cannot be reached."""


class Objects:
    def __init__(self, client: Any, bucket: str, cache: ImageCache):
        self.client = client
        self.bucket = bucket
        self.cache = cache

    def read(self, key: str) -> bytes:
        try:
            obj = self.client.get_object(Bucket=self.bucket, Key=key)
            if int(obj.get("ContentLength") or 0) > MAX_OBJECT_READ:
                raise ObjectMissing(f"{key}: larger than {MAX_OBJECT_READ} bytes")
            body: bytes = obj["Body"].read()
            return body
        except ClientError as exc:
            code = exc.response.get("Error", {}).get("Code", "?")
            raise ObjectMissing(f"{key}: {code}") from None
        except BotoCoreError as exc:
            raise ObjectMissing(f"{key}: the S3 store is unreachable ({type(exc).__name__})") from None

    def rendered(self, key: str, sha256: str | None, pixel_format: str | None, fmt: str) -> bytes:
        """The image decoded from its .jxl; keyed by the object's checksum (keys are never overwritten)."""
        return self.cache.get_keyed(("s3", key, sha256 or "", fmt), lambda: self.read(key), pixel_format, fmt)

    def readable(self) -> tuple[bool, str]:
        try:
            self.client.head_bucket(Bucket=self.bucket)
            return True, "ok"
        except (ClientError, BotoCoreError) as exc:
            return False, f"{type(exc).__name__}: {exc}"[:300]
