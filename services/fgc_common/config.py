"""Typed settings from one rig TOML file, one table a service, with FGC_<TABLE>__<KEY> env overrides.

Every service validates [rig], [broker], [logging] and its own table; extra keys in those tables are
an error naming the key, so a typo fails at start rather than being silently ignored.
"""

from __future__ import annotations

import hashlib
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, create_model, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict, TomlConfigSettingsSource

from . import registry

DEFAULT_CONFIG = Path("config/sim.toml")


class Section(BaseModel):
    """Base for every config table: unknown keys are rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class RigSettings(Section):
    name: str = Field("rig1", pattern=registry.RIG_NAME_PATTERN, description="rig id, the second topic segment")


class BrokerSettings(Section):
    """Where the broker is and who this client is on it (fgc_common.credentials resolves user and password)."""

    host: str = Field("127.0.0.1", min_length=1, description="MQTT broker host")
    port: int = Field(1883, ge=1, le=65535, description="MQTT broker port")
    keepalive_s: int = Field(30, ge=5, le=3600, description="MQTT keepalive")
    username: str = Field("", description='broker user; "" = the service\'s own name (each service is its own user)')
    # a SecretStr never shows up in a repr, a log line or the published config digest
    password: SecretStr = Field(SecretStr(""), description="broker password (discouraged: use password_file)")
    password_file: str = Field(
        "", description='file holding the password; "" = <credentials_dir>/<username>.password when it exists'
    )
    credentials_dir: str = Field("run/credentials", description="directory of the per-user password files")
    tls_ca: str = Field("", description="CA certificate file; non-empty = connect with TLS and verify the broker")
    tls_cert: str = Field("", description="client certificate file (optional; with tls_key)")
    tls_key: str = Field("", description="client certificate's private key file (optional; with tls_cert)")

    @model_validator(mode="after")
    def _client_certificate_pair(self) -> BrokerSettings:
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ValueError("tls_cert and tls_key go together: give both or neither")
        if self.tls_cert and not self.tls_ca:
            raise ValueError("a client certificate (tls_cert) needs TLS: set tls_ca too")
        return self


class LoggingSettings(Section):
    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    format: Literal["text", "json"] = "text"


class ConfigError(Exception):
    """A bad config file or value; the message names the file, table and key."""


M = TypeVar("M", bound=BaseModel)


@dataclass(frozen=True)
class ServiceConfig(Generic[M]):
    path: Path
    rig: RigSettings
    broker: BrokerSettings
    logging: LoggingSettings
    service: M
    table: str

    @property
    def digest(self) -> str:
        """sha256 of the validated settings, reported in the service status."""
        blob = "|".join(m.model_dump_json() for m in (self.rig, self.broker, self.service))
        return "sha256:" + hashlib.sha256(blob.encode()).hexdigest()[:16]


def config_path(explicit: str | os.PathLike[str] | None = None) -> Path:
    if explicit:
        return Path(explicit)
    return Path(os.environ.get("FGC_CONFIG", DEFAULT_CONFIG))


def load_config(
    table: str | None, model: type[M] | None, path: str | os.PathLike[str] | None = None
) -> ServiceConfig[M]:
    """Load and validate [rig], [broker], [logging] and [<table>] from the rig TOML file."""
    path = file = config_path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found (set --config or FGC_CONFIG)")
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    if table is not None and table not in raw:
        raise ConfigError(f"{path}: missing table [{table}]")

    class _Root(BaseSettings):
        model_config = SettingsConfigDict(
            env_prefix="FGC_", env_nested_delimiter="__", extra="ignore", case_sensitive=False
        )

        @classmethod
        def settings_customise_sources(
            cls,
            settings_cls: type[BaseSettings],
            init_settings: PydanticBaseSettingsSource,
            env_settings: PydanticBaseSettingsSource,
            dotenv_settings: PydanticBaseSettingsSource,
            file_secret_settings: PydanticBaseSettingsSource,
        ) -> tuple[PydanticBaseSettingsSource, ...]:
            return (env_settings, TomlConfigSettingsSource(settings_cls, toml_file=file))

    fields: dict[str, Any] = {
        "rig": (RigSettings, RigSettings()),
        "broker": (BrokerSettings, BrokerSettings()),
        "logging": (LoggingSettings, LoggingSettings()),
    }
    if table is not None and model is not None:
        fields[table] = (model, ...)
    root = create_model(f"Root_{table}", __base__=_Root, **fields)
    try:
        loaded: Any = root()
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc)) from None
    service: Any = getattr(loaded, table) if table else None  # None only for load_common
    return ServiceConfig(
        path=path,
        rig=loaded.rig,
        broker=loaded.broker,
        logging=loaded.logging,
        service=service,
        table=table or "",
    )


def load_common(path: str | os.PathLike[str] | None = None) -> ServiceConfig[Any]:
    """Only [rig], [broker], [logging]: for tools (the CLI) that belong to no service table."""
    return load_config(None, None, path)


def format_validation_error(path: Path, exc: ValidationError) -> str:
    lines = [f"{path}: invalid configuration"]
    for err in exc.errors():
        loc = [str(p) for p in err["loc"]]
        table, key = (loc[0], ".".join(loc[1:])) if loc else ("?", "?")
        got = err.get("input")
        shown = "" if err["type"] in ("missing",) or isinstance(got, dict) else f" (got {got!r})"
        lines.append(f"  [{table}] {key or '(table)'}: {err['msg']}{shown}")
    return "\n".join(lines)
