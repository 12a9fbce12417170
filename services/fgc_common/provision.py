"""The broker's side of access control: users' passwords, the hashed password file, the ACL, mosquitto.conf.

    python -m fgc_common.provision credentials     # every missing password, then passwd + acl (`make credentials`)
    python -m fgc_common.provision certs           # test CA + server certificate (`make certs`)
    python -m fgc_common.provision client-cert alice   # a client certificate signed by that CA
    python -m fgc_common.provision rotate scheduler    # a new password for one user, then passwd again
    python -m fgc_common.provision conf            # run/mosquitto/mosquitto.conf for `make run` (+ container.conf)
    python -m fgc_common.provision broker          # all of it that is missing, then conf (deploy/scripts/broker.sh)
    python -m fgc_common.provision make-run run/identity   # credentials + each program's own copy (run.sh)

Every file is written whole to a temporary name and renamed (a broker reloading on SIGHUP never reads
half a file); secrets are 0600 in 0700 directories. The password file uses Mosquitto's own format
(PBKDF2-SHA512, `$7$<iterations>$<salt>$<hash>`, what `mosquitto_passwd` writes). The users and the ACL
come from fgc_common.access; the broker-side settings from the [mosquitto] table.
"""

from __future__ import annotations

import argparse
import base64
import getpass
import hashlib
import hmac
import os
import secrets
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

from pydantic import Field, field_validator

from . import access, registry
from .config import BrokerSettings, ConfigError, Section, load_config
from .credentials import PASSWORD_SUFFIX
from .schemas import MAX_PAYLOAD_BYTES

REPO = Path(__file__).resolve().parents[2]
BASE_CONF = REPO / "deploy" / "mosquitto" / "test.conf"
CERTS_SCRIPT = REPO / "deploy" / "mosquitto" / "certs.sh"
PLAIN_BIND = "127.0.0.1"  # the password-only listener never leaves the host
ITERATIONS = 101  # mosquitto_passwd's default; the generated passwords are 256-bit random, not guessable
USER_NAME = registry.BROKER_USER_PATTERN
# where compose mounts the broker's files (container.conf uses these paths; docs/security.md)
CONTAINER_CONF_DIR = "/etc/fgc/mosquitto"
CONTAINER_TLS_DIR = "/etc/fgc/tls"
CONTAINER_PERSISTENCE = "/var/lib/mosquitto/"
# The broker's max_packet_size: an event may not exceed MAX_PAYLOAD_BYTES, and a PUBLISH packet adds its
# header, topic and v5 properties (a few hundred bytes here). The margin lets a payload somewhat over the
# limit still reach its consumers, who reject it with input.too_large; a larger one the broker refuses
# (it disconnects the sender), so nothing much larger than an event is queued, delivered or stored.
MAX_PACKET_BYTES = MAX_PAYLOAD_BYTES + 8 * 1024


class MosquittoSettings(Section):
    """[mosquitto]: the broker's own settings (the clients' side is [broker])."""

    dir: str = Field("run/mosquitto", description="generated mosquitto.conf, passwd, acl, and the persistence")
    tls_port: int = Field(8883, ge=0, le=65535, description="TLS listener for remote operators; 0 = none")
    tls_bind: str = Field(
        "127.0.0.1", description="address of the TLS listener: the rig's LAN address or 0.0.0.0 for remote access"
    )
    tls_dir: str = Field("run/tls", description="ca.crt, ca.key, server.crt, server.key (make certs)")
    tls_hosts: list[str] = Field(
        ["localhost", "127.0.0.1"], description="DNS names and IP addresses the server certificate is valid for"
    )
    tls_days: int = Field(825, ge=1, le=3650, description="validity of the generated server and client certificates")
    ca_days: int = Field(3650, ge=1, le=36500, description="validity of the generated CA (made once, kept)")
    renew_days: int = Field(
        30, ge=1, le=365, description="issue the server certificate again when it expires within this many days"
    )
    crl_file: str = Field(
        "", description='a certificate revocation list the TLS listener checks client certificates against; "" = none'
    )
    require_certificate: bool = Field(
        False,
        description="TLS clients must present a certificate of the CA; its CN is then their user (no password)",
    )
    replay_topics: list[str] = Field(
        ["replay/#"],
        description="where the replay user may publish: replay/# by default; fgc/<rig>/# or fgc/+/# only on purpose",
    )
    operators: list[str] = Field(["operator"], description="users with the operator role")
    viewers: list[str] = Field(["viewer"], description="users with the read-only viewer role")
    encoder_worker_instances: list[str] = Field(
        ["0", "1", "2", "3"], description="one user encoder_worker_<instance> for each replica that may run"
    )

    @field_validator("replay_topics")
    @classmethod
    def _filters(cls, filters: list[str]) -> list[str]:
        for f in filters:
            levels = f.split("/")
            bad_hash = "#" in f and (levels[-1] != "#" or f.count("#") > 1)
            if not f or bad_hash or any("+" in lv and lv != "+" for lv in levels) or f.startswith("$"):
                raise ValueError(f"{f!r} is not an MQTT topic filter")
        return filters

    @field_validator("operators", "viewers", "encoder_worker_instances")
    @classmethod
    def _names(cls, names: list[str]) -> list[str]:
        import re

        for n in names:
            if not re.match(USER_NAME, n):
                raise ValueError(f"{n!r} is not a user name (letters, digits, _ and -)")
        if len(set(names)) != len(names):
            raise ValueError("names repeat")
        return names

    def rig_users(self) -> dict[str, access.Role]:
        """Every broker user of the rig and its role (fgc_common.access.users with these names)."""
        instances = {"encoder_worker": self.encoder_worker_instances}
        taken = set(access.users((), (), instances))
        clash = sorted((set(self.operators) | set(self.viewers)) & taken | set(self.operators) & set(self.viewers))
        if clash:
            raise ConfigError(f"[mosquitto] operators/viewers: {', '.join(clash)} is already another user")
        return access.users(self.operators, self.viewers, instances, self.replay_topics)

    def remote_users(self) -> list[str]:
        """The users the TLS listener admits: people (operators, viewers), never a service."""
        return [*self.operators, *self.viewers]


# ---- passwords -----------------------------------------------------------------------------------


def new_password() -> str:
    return secrets.token_urlsafe(32)


def hash_password(password: str, salt: bytes | None = None, iterations: int = ITERATIONS) -> str:
    """Mosquitto's PBKDF2-SHA512 entry: `$7$<iterations>$<base64 salt>$<base64 hash>`."""
    salt = secrets.token_bytes(12) if salt is None else salt
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, iterations)
    return f"$7${iterations}${base64.b64encode(salt).decode()}${base64.b64encode(digest).decode()}"


def verify_password(entry: str, password: str) -> bool:
    """Whether a `$7$` entry (ours or mosquitto_passwd's) matches `password`."""
    parts = entry.split("$")
    if len(parts) != 5 or parts[1] != "7":
        raise ValueError("not a PBKDF2-SHA512 ($7$) entry")
    salt = base64.b64decode(parts[3])
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, int(parts[2]))
    return hmac.compare_digest(base64.b64encode(digest).decode(), parts[4])


def private_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    return path


def write_private(path: Path, text: str, mode: int = 0o600) -> None:
    """Write `text` to `path` atomically (temp + fsync + rename), with `mode` (owner-only by default)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def ensure_passwords(broker: BrokerSettings, users: list[str]) -> list[str]:
    """A password file for every user that has none yet; returns the users created."""
    private_dir(Path(broker.credentials_dir))
    created = []
    for user in users:
        path = Path(broker.credentials_dir) / f"{user}{PASSWORD_SUFFIX}"
        if not path.is_file():
            write_private(path, new_password() + "\n")
            created.append(user)
    return created


def rotate(broker: BrokerSettings, user: str) -> Path:
    path = Path(broker.credentials_dir) / f"{user}{PASSWORD_SUFFIX}"
    write_private(path, new_password() + "\n")
    return path


def render_passwd(broker: BrokerSettings, users: list[str]) -> str:
    lines = []
    for user in users:
        path = Path(broker.credentials_dir) / f"{user}{PASSWORD_SUFFIX}"
        lines.append(f"{user}:{hash_password(path.read_text().strip())}")
    return "\n".join(lines) + "\n"


REMOTE_PASSWD = "passwd-remote"  # the TLS listener's password file: people only
REMOTE_ACL = "acl-remote"  # and its ACL: people only (a certificate named like a service gets nothing)


def write_auth_files(
    settings: MosquittoSettings,
    broker: BrokerSettings,
    extra: Mapping[str, access.Grant] | None = None,
    out_dir: Path | None = None,
) -> tuple[Path, Path]:
    """passwd and acl for every rig user (plus `extra` users with raw grants), and passwd-remote with
    only the people (the TLS listener's); missing passwords created."""
    rig_users = settings.rig_users()
    names = [*rig_users, *(extra or {})]
    ensure_passwords(broker, names)
    out = private_dir(Path(out_dir or settings.dir))
    passwd, acl = out / "passwd", out / "acl"
    write_private(passwd, render_passwd(broker, names))
    write_private(out / REMOTE_PASSWD, render_passwd(broker, settings.remote_users()))
    write_private(acl, access.render_acl(rig_users, extra))
    people = {u: rig_users[u] for u in settings.remote_users()}
    write_private(out / REMOTE_ACL, access.render_acl(people))
    return passwd, acl


def stage_identities(
    settings: MosquittoSettings, broker: BrokerSettings, dest: Path, owners: Mapping[str, str] | None = None
) -> dict[str, Path]:
    """`make run`'s LoadCredential: `<dest>/<program>/` with copies of that program's own passwords and
    nothing else (0400 in 0500), owned by `owners[program]` when given (run as root). Returns the dirs."""
    instances = {"encoder_worker": settings.encoder_worker_instances}
    out: dict[str, Path] = {}
    private_dir(dest)
    for svc in registry.SERVICES:
        users = access.process_users(svc.name, instances)
        if not users:
            continue
        d = dest / svc.name
        d.mkdir(exist_ok=True)
        d.chmod(0o700)
        for stale in d.iterdir():
            stale.unlink()
        for user in users:
            src = Path(broker.credentials_dir) / f"{user}{PASSWORD_SUFFIX}"
            write_private(d / src.name, src.read_text(), mode=0o400)
        if owners and svc.name in owners:
            hand_over(d, owners[svc.name])
        d.chmod(0o500)
        out[svc.name] = d
    if owners:  # the programs' users must reach their own directory, and nobody else's
        dest.chmod(0o711)
    return out


# ---- mosquitto.conf ------------------------------------------------------------------------------


def render_conf(
    settings: MosquittoSettings,
    *,
    port: int,
    passwd: str,
    acl: str,
    persistence: str,
    tls_dir: str,
    run_as: str | None = None,
    bind: str = PLAIN_BIND,
    base: str | None = None,
    remote_passwd: str | None = None,
) -> str:
    """The base config (deploy/mosquitto/test.conf) plus the listeners and the access files.

    Each listener has its own settings: the loopback one takes every user of `passwd`; the TLS one,
    the only one a LAN reaches, only the people of `remote_passwd` (default: passwd-remote beside
    passwd), or with `require_certificate` the CN of a client certificate as the user, no password;
    its ACL (acl-remote beside acl) has blocks for people only, so even a certificate named like a
    service may do nothing. A service never has a reason to come from the network.
    """
    tls = Path(tls_dir)
    remote = remote_passwd or str(Path(passwd).with_name(REMOTE_PASSWD))
    remote_acl = str(Path(acl).with_name(REMOTE_ACL))
    lines = [
        "# every listener its own users: the TLS listener admits people only (docs/security.md); Mosquitto",
        "# wants this before any other security setting",
        "per_listener_settings true",
        (BASE_CONF.read_text() if base is None else base).rstrip("\n"),
        "",
        "# ---- generated by fgc_common.provision from the [mosquitto] and [broker] tables ----",
        f"max_packet_size {MAX_PACKET_BYTES}",
        f"persistence_location {persistence}",
        *([f"user {run_as}"] if run_as else []),
        "# the client id is the user name: nobody can take over another user's session (docs/security.md)",
        f"listener {port} {bind}",
        "allow_anonymous false",
        f"password_file {passwd}",
        f"acl_file {acl}",
        "use_username_as_clientid true",
    ]
    if settings.tls_port:
        lines += [
            f"listener {settings.tls_port} {settings.tls_bind}",
            "allow_anonymous false",
            f"acl_file {remote_acl}",
            "use_username_as_clientid true",
            f"cafile {tls / 'ca.crt'}",
            f"certfile {tls / 'server.crt'}",
            f"keyfile {tls / 'server.key'}",
        ]
        if settings.require_certificate:
            lines += ["require_certificate true", "use_identity_as_username true"]
        else:
            lines += ["require_certificate false", f"password_file {remote}"]
        if settings.crl_file:
            lines.append(f"crlfile {Path(settings.crl_file).absolute()}")
    return "\n".join(lines) + "\n"


BROKER_TLS_FILES = ("ca.crt", "server.crt", "server.key")


def write_conf(settings: MosquittoSettings, broker: BrokerSettings, owner: str | None = None) -> Path:
    """run/mosquitto/mosquitto.conf for a broker on this host, and container.conf for compose.

    The broker reads its own copy of the TLS files (`<dir>/tls/`): the CA's key, which mints client
    certificates, stays in tls_dir where only its owner (root on a rig) reads it. `owner`: the OS user
    the broker runs as (systemd's fgc-broker, `make run` as root): every file it reads is handed to it.
    """
    d = Path(settings.dir).absolute()
    tls_copy = d / "tls"
    if settings.tls_port:
        private_dir(tls_copy)
        for name in BROKER_TLS_FILES:
            src = Path(settings.tls_dir) / name
            write_private(tls_copy / name, src.read_text(), mode=0o600 if name.endswith(".key") else 0o644)
    conf = render_conf(
        settings,
        port=broker.port,
        passwd=str(d / "passwd"),
        acl=str(d / "acl"),
        persistence=f"{d}/",
        tls_dir=str(tls_copy),
        run_as=owner or getpass.getuser(),  # as root, mosquitto would drop to a user that cannot read run/
    )
    container = render_conf(
        settings,
        port=broker.port,
        passwd=f"{CONTAINER_CONF_DIR}/passwd",
        acl=f"{CONTAINER_CONF_DIR}/acl",
        persistence=CONTAINER_PERSISTENCE,
        tls_dir=CONTAINER_TLS_DIR,
    )
    write_private(d / "mosquitto.conf", conf, mode=0o644)
    write_private(d / "container.conf", container, mode=0o644)
    if owner:
        hand_over(d, owner)
    return d / "mosquitto.conf"


def write_bridge(config_path: Path, rig: str, settings: MosquittoSettings) -> str:
    """The bridge to the site when the rig TOML has [uplink.bridge] with a host (docs/fleet.md): its own
    0600 file (it holds the bridge user's password) and the line that includes it; "" otherwise."""
    import tomllib

    from .site_registry import render_bridge

    try:
        raw = tomllib.loads(config_path.read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return ""
    uplink = raw.get("uplink") or {}
    bridge = uplink.get("bridge") or {}
    if not isinstance(bridge, dict) or not bridge.get("host"):
        return ""
    try:
        password = Path(bridge["password_file"]).read_text().strip()
    except (KeyError, OSError) as exc:
        raise ConfigError(f"[uplink.bridge] password_file: {exc}") from None
    ca = str(Path(uplink.get("ca_file", "")).absolute())
    conf_d = private_dir(Path(settings.dir).absolute() / "conf.d")
    block = render_bridge(rig, bridge["host"], int(bridge.get("port", 8883)), bridge.get("user", ""), password, ca)
    write_private(conf_d / "bridge.conf", block)
    return f"include_dir {conf_d}\n"


def with_bridge(conf: Path, config_path: Path, rig: str, settings: MosquittoSettings, owner: str | None = None) -> Path:
    """`conf` with the rig's bridge to the site appended when its uplink has a live path (write_bridge);
    `owner`: the broker's OS user, who must read the bridge's file (it holds the bridge password)."""
    bridge = write_bridge(config_path, rig, settings)
    if bridge:
        with open(conf, "a") as f:
            f.write(bridge)
        if owner:
            hand_over(Path(settings.dir).absolute() / "conf.d", owner)
    return conf


def hand_over(directory: Path, owner: str) -> None:
    """chown `directory` and everything in it to `owner` (and its primary group)."""
    import pwd

    pw = pwd.getpwnam(owner)
    for path in [directory, *directory.rglob("*")]:
        os.lchown(path, pw.pw_uid, pw.pw_gid)


# ---- certificates --------------------------------------------------------------------------------


def certs(settings: MosquittoSettings, *, client: str | None = None) -> None:
    """The test CA and server certificate (kept if present), or one client certificate."""
    args = ["client", settings.tls_dir, client] if client else ["server", settings.tls_dir, *settings.tls_hosts]
    env = {
        **os.environ,
        "FGC_TLS_DAYS": str(settings.tls_days),
        "FGC_CA_DAYS": str(settings.ca_days),
        "FGC_TLS_RENEW_DAYS": str(settings.renew_days),
    }
    res = subprocess.run(["bash", str(CERTS_SCRIPT), *args], env=env, stdout=sys.stderr)  # stdout: the conf path
    if res.returncode != 0:
        raise ConfigError(f"{CERTS_SCRIPT.name} {' '.join(args)} failed (exit {res.returncode})")


# ---- command line --------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fgc_common.provision", description=__doc__.split("\n")[0])
    parser.add_argument("--config", help="rig TOML (default $FGC_CONFIG or config/sim.toml)")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("credentials", help="create missing passwords; write passwd and acl")
    sub.add_parser("conf", help="write mosquitto.conf (this host) and container.conf (compose)")
    br = sub.add_parser("broker", help="credentials, certs (when tls_port is set) and conf; prints the conf path")
    br.add_argument("--owner", help="the OS user the broker runs as: its files are handed to it (run as root)")
    sub.add_parser("certs", help="test CA and server certificate for the TLS listener")
    cc = sub.add_parser("client-cert", help="a client certificate signed by the test CA")
    cc.add_argument("name")
    mr = sub.add_parser("make-run", help="credentials, then each program's own passwords in DEST/<program>/")
    mr.add_argument("dest")
    mr.add_argument("--own", action="store_true", help="hand each directory to the program's OS user fgc-<name>")
    mr.add_argument("--broker-owner", help="also the broker's files, handed to this OS user; prints the conf path")
    rot = sub.add_parser("rotate", help="a new password for USER; then reload the broker, restart USER's client")
    rot.add_argument("user")
    args = parser.parse_args(argv)
    try:
        cfg = load_config("mosquitto", MosquittoSettings, args.config)
        s, b = cfg.service, cfg.broker
        if args.command == "credentials":
            created = ensure_passwords(b, list(s.rig_users()))
            passwd, acl = write_auth_files(s, b)
            print(f"{len(s.rig_users())} users ({len(created)} new) in {b.credentials_dir}; wrote {passwd}, {acl}")
        elif args.command == "conf":
            print(with_bridge(write_conf(s, b), cfg.path, cfg.rig.name, s))
        elif args.command == "broker":
            write_auth_files(s, b)
            if s.tls_port:
                certs(s)
            print(with_bridge(write_conf(s, b, owner=args.owner), cfg.path, cfg.rig.name, s, args.owner))
        elif args.command == "make-run":
            from .confinement import program_users

            write_auth_files(s, b)
            stage_identities(s, b, Path(args.dest), program_users() if args.own else None)
            if args.broker_owner:
                if s.tls_port:
                    certs(s)
                print(
                    with_bridge(write_conf(s, b, owner=args.broker_owner), cfg.path, cfg.rig.name, s, args.broker_owner)
                )
        elif args.command == "certs":
            certs(s)
        elif args.command == "client-cert":
            if args.name not in s.remote_users():
                raise ConfigError(
                    f"{args.name!r} is no operator or viewer ([mosquitto] operators, viewers): the certificate's "
                    "name is the broker user it logs in as, and services never come in over TLS"
                )
            certs(s, client=args.name)
        elif args.command == "rotate":
            if args.user not in s.rig_users():
                raise ConfigError(f"{args.user!r} is no user of this rig (see [mosquitto] and docs/security.md)")
            path = rotate(b, args.user)
            write_auth_files(s, b)
            print(f"new password in {path}; send the broker SIGHUP (or restart it), then restart {args.user}")
    except ConfigError as exc:
        print(f"provision: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
