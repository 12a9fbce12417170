"""The client-side resolver, identity slots, and the broker files `make credentials` writes (no broker)."""

from __future__ import annotations

import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from fgc_common import provision
from fgc_common.config import BrokerSettings, ConfigError, load_config
from fgc_common.credentials import claim_slot, resolve

REPO = Path(__file__).resolve().parents[2]


def settings(tmp_path: Path, **kw) -> BrokerSettings:
    return BrokerSettings(credentials_dir=str(tmp_path / "cred"), **kw)


def write(path: Path, text: str, mode: int = 0o600) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    path.chmod(mode)
    return path


def test_resolver_follows_the_broker_contract(tmp_path):
    b = settings(tmp_path)
    assert resolve(b, "scheduler").username == "scheduler"  # "" = the service's own name
    missing = resolve(b, "scheduler")
    assert missing.password is None and "does not exist" in missing.source
    write(tmp_path / "cred" / "scheduler.password", "s3cret\n")
    found = resolve(b, "scheduler")
    assert (found.username, found.password, found.source) == (
        "scheduler",
        "s3cret",
        str(tmp_path / "cred/scheduler.password"),
    )
    assert "s3cret" not in repr(found)
    write(tmp_path / "cred" / "alice.password", "alice-pw")
    assert resolve(settings(tmp_path, username="alice"), "operator").password == "alice-pw"
    own = write(tmp_path / "elsewhere", "file-pw")
    assert resolve(settings(tmp_path, password_file=str(own)), "scheduler").password == "file-pw"
    assert resolve(settings(tmp_path, password="inline", password_file=str(own)), "x").password == "inline"
    with pytest.raises(ConfigError, match="nope"):
        resolve(settings(tmp_path, password_file=str(tmp_path / "nope")), "scheduler")
    write(tmp_path / "empty", "\n")
    with pytest.raises(ConfigError, match="empty"):
        resolve(settings(tmp_path, password_file=str(tmp_path / "empty")), "scheduler")


def test_the_password_stays_out_of_reprs_and_the_digest(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('[broker]\npassword = "hunter2"\n')
    loaded = load_config(None, None, cfg)
    assert "hunter2" not in repr(loaded.broker) and "hunter2" not in loaded.broker.model_dump_json()
    assert loaded.broker.password.get_secret_value() == "hunter2"
    cfg.write_text('[broker]\ntls_cert = "c.pem"\n')
    with pytest.raises(ConfigError, match="tls_cert and tls_key"):
        load_config(None, None, cfg)


def test_replicas_claim_distinct_identities_and_a_dead_ones_slot_is_free_again(tmp_path):
    b = settings(tmp_path)
    for i in (0, 1, 10, 2):
        write(tmp_path / "cred" / f"encoder_worker_{i}.password", f"pw{i}")
    locks = tmp_path / "spool" / ".slots"
    first, second = claim_slot(b, "encoder_worker", locks), claim_slot(b, "encoder_worker", locks)
    assert (first.username, second.username) == ("encoder_worker_0", "encoder_worker_1")
    assert first.lock_path == tmp_path / "cred" / "encoder_worker_0.password"  # the identity's own file
    assert not locks.exists()  # no extra files where every identity has a password file
    with pytest.raises(ConfigError, match="already running"):
        claim_slot(b, "encoder_worker", locks, instance="1")
    first.release()
    assert claim_slot(b, "encoder_worker", locks).username == "encoder_worker_0"
    # another process (a replica in another container mounting the same files) sees the same locks
    code = (
        "import sys; from pathlib import Path; from fgc_common.config import BrokerSettings;"
        "from fgc_common.credentials import claim_slot;"
        f"b = BrokerSettings(credentials_dir={str(tmp_path / 'cred')!r});"
        "print(claim_slot(b, 'encoder_worker', Path('x')).username)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.stdout.strip() == "encoder_worker_2", out.stderr  # 0 and 1 are held here; 2 before 10
    rest = [claim_slot(b, "encoder_worker", locks) for _ in range(2)]
    assert [s.username for s in rest] == ["encoder_worker_2", "encoder_worker_10"]
    with pytest.raises(ConfigError, match="every encoder_worker identity is taken"):
        claim_slot(b, "encoder_worker", locks)


def test_without_password_files_slots_are_locks_in_the_shared_directory(tmp_path):
    b = settings(tmp_path)
    locks = tmp_path / "spool" / ".slots"
    a, c = claim_slot(b, "encoder_worker", locks), claim_slot(b, "encoder_worker", locks)
    assert (a.instance, c.instance) == ("0", "1") and (locks / "encoder_worker_0.lock").exists()
    assert claim_slot(settings(tmp_path, username="encoder_worker_7"), "encoder_worker", locks).instance == "7"


def test_make_credentials_writes_private_files_once_and_rotate_changes_one(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(
        f'[broker]\ncredentials_dir = "{tmp_path / "cred"}"\n'
        f'[mosquitto]\ndir = "{tmp_path / "mq"}"\noperators = ["operator", "alice"]\nencoder_worker_instances = ["0"]\n'
    )
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "fgc_common.provision", "--config", str(cfg), *a], capture_output=True, text=True
    )
    assert run("credentials").returncode == 0
    cred = tmp_path / "cred"
    users = sorted(p.stem for p in cred.glob("*.password"))
    assert users == sorted(
        [
            "motor_gateway",
            "scheduler",
            "camera_service",
            "encoder_worker_0",
            "recorder",
            "dashboard",
            "dashboard_control",
            "uplink",
            "replay",
            "operator",
            "alice",
            "viewer",
        ]
    )
    assert stat.S_IMODE(cred.stat().st_mode) == 0o700
    assert {stat.S_IMODE(p.stat().st_mode) for p in cred.iterdir()} == {0o600}
    for name in ("passwd", "acl"):
        assert stat.S_IMODE((tmp_path / "mq" / name).stat().st_mode) == 0o600
    passwd = dict(ln.split(":", 1) for ln in (tmp_path / "mq" / "passwd").read_text().splitlines())
    assert set(passwd) == set(users)
    assert all(provision.verify_password(passwd[u], (cred / f"{u}.password").read_text().strip()) for u in users)
    assert (
        "user alice\ntopic write fgc/+/control/set\ntopic write fgc/+/error\ntopic read fgc/+/#"
        in (tmp_path / "mq" / "acl").read_text()
    )
    before = {u: (cred / f"{u}.password").read_text() for u in users}
    assert run("credentials").returncode == 0  # idempotent: nobody's password changes
    assert before == {u: (cred / f"{u}.password").read_text() for u in users}
    res = run("rotate", "scheduler")
    assert res.returncode == 0 and "SIGHUP" in res.stdout
    after = {u: (cred / f"{u}.password").read_text() for u in users}
    assert [u for u in users if after[u] != before[u]] == ["scheduler"]
    passwd = dict(ln.split(":", 1) for ln in (tmp_path / "mq" / "passwd").read_text().splitlines())
    assert provision.verify_password(passwd["scheduler"], after["scheduler"].strip())
    assert run("rotate", "mallory").returncode == 2
    cfg.write_text(cfg.read_text().replace('["operator", "alice"]', '["recorder"]'))
    res = run("credentials")
    assert res.returncode == 2 and "recorder is already another user" in res.stderr


def test_our_hashes_and_mosquitto_passwd_s_are_the_same_format(tmp_path):
    ours = provision.hash_password("correct horse")
    assert ours.startswith("$7$101$") and provision.verify_password(ours, "correct horse")
    assert not provision.verify_password(ours, "correct horse!")
    tool = shutil.which("mosquitto_passwd")
    if tool is None:
        pytest.skip("mosquitto_passwd not installed (Debian package mosquitto)")
    f = write(tmp_path / "pw", "")
    subprocess.run([tool, "-b", str(f), "someone", "battery staple"], check=True)
    theirs = f.read_text().strip().split(":", 1)[1]
    assert provision.verify_password(theirs, "battery staple") and not provision.verify_password(theirs, "x")
    # (that mosquitto accepts our hashes is what every test broker shows: they all use them)


def test_generated_conf_keeps_the_password_listener_on_loopback(tmp_path):
    s = provision.MosquittoSettings(dir=str(tmp_path), tls_port=18883, tls_bind="0.0.0.0", require_certificate=True)
    conf = provision.render_conf(
        s, port=1999, passwd="/p", acl="/a", persistence="/d/", tls_dir="/t", base="persistence true\n"
    )
    lines = conf.splitlines()
    assert "allow_anonymous true" not in conf
    assert "listener 1999 127.0.0.1" in lines and "listener 18883 0.0.0.0" in lines
    assert lines.count("use_username_as_clientid true") == 2  # on both listeners
    assert "require_certificate true" in lines and "cafile /t/ca.crt" in lines
    assert "allow_anonymous false" in (REPO / "deploy" / "mosquitto" / "test.conf").read_text().splitlines()


def test_the_generated_files_are_never_committed():
    ignored = subprocess.run(
        ["git", "check-ignore", "run/credentials/x.password", "run/mosquitto/passwd", "run/tls/ca.key"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert len(ignored.stdout.split()) == 3, "run/ must stay in .gitignore"
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True).stdout.split()
    assert not [f for f in tracked if f.endswith((".password", ".key")) or f.endswith("passwd")]


def test_env_var_override_reaches_the_resolver(tmp_path, monkeypatch):
    write(tmp_path / "cred" / "viewer.password", "v")
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[broker]\n")
    monkeypatch.setenv("FGC_BROKER__CREDENTIALS_DIR", str(tmp_path / "cred"))
    monkeypatch.setenv("FGC_BROKER__USERNAME", "viewer")
    assert resolve(load_config(None, None, cfg).broker, "operator").password == "v"
