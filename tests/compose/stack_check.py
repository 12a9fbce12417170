"""`make test-compose`: the sim profile of deploy/compose.yaml built and run in Docker, checked from outside.

Builds every image with no cache (the debootstrapped base image reused) and again after a Python source
change (warm), provisions the bus credentials in a directory of its own, starts the sim profile on a free
broker port with the fake cameras on 127.0.<FGC_TEST_NET>.x, then checks: .jxl files of all four cameras in
the data volume and their CamEvents seen with mosquitto_sub (as a read-only user); a control request from
the CLI (as the operator) changes the scheduler's retained state; the encoder-worker killed is
restarted and every frame event gets its stored image; the dashboard's /healthz; the recorder's database
readable through a read-only mount (as the dashboard mounts it); `--scale encoder-worker=2` shares the
frames with none lost or doubled; every health check; every container confined (no capability even as
root, no raw socket, no-new-privileges, a read-only root, memory and pids limits, only its own
credentials). Tears everything down (volumes, test images, credentials) and prints image sizes, build
times, seconds from `up` to the first capture and each container's memory and pids.

usage: .venv/bin/python -m tests.compose.stack_check   (make test-compose; needs root and a Docker engine)
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections import Counter
from pathlib import Path

from tests.compose.stack import (
    COMPOSE_FILE,
    IMAGES,
    REPO,
    CheckFailed,
    Project,
    Watcher,
    broker_answers,
    camera_net,
    docker,
    free_port,
    image_size,
    login,
    report,
    retained,
    wait_for,
)

RIG = "rig1"  # [rig] name of config/sim.toml
LABELS = {"cam0", "cam1", "cam2", "cam3"}
DATA_ROOT = "/var/lib/fgc"  # the data volume's mount point in the containers


def log(msg: str) -> None:
    print(f"[test-compose {time.strftime('%H:%M:%S')}] {msg}", flush=True)


WATCH_USER, PROBE_USER = "compose_watch", "compose_probe"  # read-only users of this test (one connection each)


def camera_service_logs_in() -> bool:
    """The C++ service reads broker credentials ([broker] credentials_dir) in this checkout."""
    src = REPO / "services" / "camera_service" / "src"
    # the overrides it reads are generated (src/generated/config_model.hpp)
    return any("CREDENTIALS_DIR" in f.read_text(errors="replace") for f in src.rglob("*.[ch]pp"))


# ---- building ------------------------------------------------------------------------------------------
def warm_tree(tmp: Path) -> Path:
    """A copy of the checkout (tracked and new files, the wheelhouse) with one Python source changed."""
    listed = subprocess.run(
        ["git", "-C", str(REPO), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        check=True,
    ).stdout
    for rel in filter(None, listed.decode().split("\0")):
        src = REPO / rel
        if src.is_file():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, tmp / rel)
    shutil.copytree(REPO / "build" / "wheelhouse", tmp / "build" / "wheelhouse", copy_function=os.link)
    probe = tmp / "services" / "scheduler" / "__init__.py"
    probe.write_text(probe.read_text() + "# warm-build probe: one changed source file\n")
    return tmp / "deploy" / "compose.yaml"


def build_images(project: Project, figures: dict) -> None:
    # FGC_TEST_COMPOSE_CACHED=1 (development only) keeps the build cache: the "cold" figure is then not one
    cached = os.environ.get("FGC_TEST_COMPOSE_CACHED") == "1"
    log(
        "first build: "
        + (
            "with the build cache (FGC_TEST_COMPOSE_CACHED=1)"
            if cached
            else "cold, --no-cache (the base image is reused)"
        )
    )
    start = time.monotonic()
    project.run("build", *([] if cached else ["--no-cache"]), timeout=1800)
    figures["build cached (not cold)" if cached else "build cold (no cache)"] = f"{time.monotonic() - start:.0f} s"
    cold_ids = {name: docker("image", "inspect", "-f", "{{.Id}}", ref(project, name)).strip() for name in IMAGES}
    with tempfile.TemporaryDirectory(prefix="fgc-warm-") as tmp:
        compose_file = warm_tree(Path(tmp))
        log("warm build: one Python source changed ...")
        start = time.monotonic()
        project.run("build", compose_file=compose_file, timeout=900)
        figures["build warm (one .py changed)"] = f"{time.monotonic() - start:.1f} s"
    for name in IMAGES:
        new_id = docker("image", "inspect", "-f", "{{.Id}}", ref(project, name)).strip()
        if new_id != cold_ids[name]:  # the cold image is untagged now: ours to remove
            docker("image", "rm", cold_ids[name], check=False)
    if docker("image", "inspect", "-f", "{{.Id}}", ref(project, "python")).strip() == cold_ids["python"]:
        raise CheckFailed("the warm build did not rebuild the Python image after a source change")
    figures["image sizes"] = ", ".join(f"{name} {image_size(ref(project, name)) / 1e6:.0f} MB" for name in IMAGES)


def ref(project: Project, name: str) -> str:
    return f"fgc/{name}:{project.env['FGC_IMAGE_TAG']}"


# ---- the checks ----------------------------------------------------------------------------------------
def jxl_files(images: Path) -> dict[str, list[Path]]:
    return {label: sorted((images / label).glob("*.jxl")) for label in LABELS if (images / label).is_dir()}


def check_first_captures(project: Project, watcher: Watcher, up_started: float, figures: dict) -> None:
    images = project.volume_path("data") / "images"
    first = wait_for("a first .jxl in the data volume", lambda: any(jxl_files(images).values()), 180, 0.2)
    assert first
    figures["up -> first .jxl"] = f"{time.monotonic() - up_started:.1f} s"
    wait_for(
        ".jxl files of all four cameras",
        lambda: {label for label, files in jxl_files(images).items() if files} == LABELS,
        90,
        0.2,
    )
    figures["up -> .jxl of all four cameras"] = f"{time.monotonic() - up_started:.1f} s"
    wait_for(
        "CamEvents (fgc.image.stored.v1) of all four cameras seen with mosquitto_sub",
        lambda: {e["data"]["label"] for _, e in watcher.events("/stored")} >= LABELS,
        60,
    )
    bad = [e for _, e in watcher.events("/stored") if e.get("type") != "fgc.image.stored.v1"]
    if bad:
        raise CheckFailed(f"messages on image/+/stored that are not CamEvents: {bad[:2]}")
    log(f"captures: .jxl of {sorted(LABELS)} in the data volume, {len(watcher.events('/stored'))} CamEvents seen")


def fgc_control(port: int, *args: str) -> None:
    """The operator's CLI, logging in as `operator` with this test's credentials."""
    env = {
        **os.environ,
        "FGC_CONFIG": str(REPO / "config" / "sim.toml"),
        "FGC_BROKER__PORT": str(port),
        "FGC_BROKER__CREDENTIALS_DIR": os.environ["FGC_TEST_COMPOSE_CREDENTIALS"],
    }
    done = subprocess.run(
        [str(REPO / ".venv" / "bin" / "fgc"), "control", *args], env=env, capture_output=True, text=True, timeout=30
    )
    if done.returncode != 0:
        raise CheckFailed(f"fgc control {' '.join(args)} failed ({done.returncode}): {done.stdout}{done.stderr}")


def scheduler_active(port: int, auth: list[str]) -> bool | None:
    state = retained(port, f"fgc/{RIG}/scheduler/state", auth)
    return None if state is None else bool(state["data"]["active"])


def set_active(port: int, auth: list[str], active: bool) -> None:
    fgc_control(port, "resume" if active else "pause")
    wait_for(
        f"the scheduler's retained state to say active={active}",
        lambda: scheduler_active(port, auth) is active,
        15,
    )


def check_control(port: int, auth: list[str]) -> None:
    if scheduler_active(port, auth) is not True:
        raise CheckFailed("the scheduler's retained state does not say active before the control request")
    set_active(port, auth, False)
    log("control: `fgc control pause` -> retained scheduler state active=false")
    set_active(port, auth, True)
    log("control: `fgc control resume` -> active=true")


def stored_path(data_volume: Path, event: dict) -> Path:
    return data_volume / Path(event["data"]["path"]).relative_to(DATA_ROOT)


def wait_all_stored(
    watcher: Watcher, data_volume: Path, since: float = 0.0, timeout: float = 90
) -> tuple[set, Counter]:
    """Every frame event seen (since) has a stored event whose .jxl exists; returns (frames, stored counts)."""

    def settled():
        frames = {(e["data"]["capture_id"], e["data"]["label"]) for _, e in watcher.events("/frame", since)}
        stored = Counter((e["data"]["capture_id"], e["data"]["label"]) for _, e in watcher.events("/stored"))
        return (frames, stored) if frames <= set(stored) else None

    try:
        frames, stored = wait_for("a stored image for every frame event", settled, timeout)
    except CheckFailed:
        frames = {(e["data"]["capture_id"], e["data"]["label"]) for _, e in watcher.events("/frame", since)}
        stored = {(e["data"]["capture_id"], e["data"]["label"]) for _, e in watcher.events("/stored")}
        raise CheckFailed(
            f"{len(frames - stored)} of {len(frames)} frames never stored: {sorted(frames - stored)[:5]}"
        ) from None
    missing = [
        p
        for _, e in watcher.events("/stored")
        if (e["data"]["capture_id"], e["data"]["label"]) in frames and not (p := stored_path(data_volume, e)).is_file()
    ]
    if missing:
        raise CheckFailed(f"stored events whose .jxl is not in the data volume: {missing[:5]}")
    return frames, stored


def check_encoder_kill(project: Project, watcher: Watcher, data_volume: Path) -> None:
    (cid,) = project.containers("encoder-worker")
    before = project.inspect(cid)
    # kill the moment a capture's frame events arrive, so that its frames are being encoded (or still queued)
    seen = len(watcher.events("/frame"))
    wait_for("the next capture's frame events", lambda: len(watcher.events("/frame")) > seen, 60, 0.01)
    os.kill(before["State"]["Pid"], 9)  # the container's init: the whole container dies as in a crash
    killed_at = time.monotonic()
    in_flight = {e["data"]["capture_id"] for _, e in watcher.events("/frame")[seen:]}
    log(f"encoder-worker: SIGKILL to its container as capture {sorted(in_flight)} arrived")

    def restarted():
        state = project.inspect(cid)
        return state["RestartCount"] > before["RestartCount"] and state["State"]["Running"]

    wait_for("the killed encoder-worker restarted by its restart policy", restarted, 90)
    log("encoder-worker: restarted by docker (restart policy)")
    wait_for(
        "two more captures after the restart",
        lambda: len({e["data"]["capture_id"] for _, e in watcher.events("/stored", killed_at)}) >= 2,
        90,
    )
    frames, stored = wait_all_stored(watcher, data_volume)
    again = sum(1 for k in frames if stored[k] > 1)
    late = sum(
        1 for t, e in watcher.events("/stored", killed_at) if e["data"]["capture_id"] in in_flight and t > killed_at
    )
    log(
        f"encoder-worker kill: all {len(frames)} frames stored; {late} frame(s) of the capture in flight stored "
        f"after the restart; {again} announced twice (at-least-once)"
    )


def check_dashboard(port: int) -> str:
    url = f"http://127.0.0.1:{port}/healthz"

    def healthz():
        try:
            with urllib.request.urlopen(url, timeout=3) as answer:
                return answer.status == 200
        except OSError:
            return False

    wait_for(f"the dashboard's {url} answering 200", healthz, 120, 1)
    log(f"dashboard: {url} -> 200")
    return "200"


def check_readonly_store(project: Project) -> int:
    """The recorder's live database read through a read-only mount of the data volume, like the dashboard."""
    query = (
        "import sqlite3; c = sqlite3.connect('file:/var/lib/fgc/db/events.sqlite?mode=ro', uri=True); "
        "print(c.execute('SELECT count(*) FROM events').fetchone()[0])"
    )
    out = docker(
        "run", "--rm", "--network", "none", "-v", f"{project.name}_data:{DATA_ROOT}:ro",
        "--entrypoint", "python", ref(project, "python"), "-c", query,
    )  # fmt: skip
    count = int(out.strip())
    if count <= 0:
        raise CheckFailed("the recorder's database read read-only holds no events")
    log(f"recorder store: {count} events readable through a read-only mount")
    return count


def check_scale(project: Project, watcher: Watcher, data_volume: Path, port: int, auth: list[str]) -> str:
    since = time.monotonic()
    project.run("up", "-d", "--no-recreate", "--scale", "encoder-worker=2", timeout=300)
    wait_for("two encoder-worker containers running", lambda: len(project.containers("encoder-worker")) == 2, 60)

    def shared():
        workers = Counter(e["data"].get("worker") for _, e in watcher.events("/stored", since))
        captures = {e["data"]["capture_id"] for _, e in watcher.events("/stored", since)}
        return len(workers) >= 2 and len(captures) >= 6

    wait_for("six captures stored by both encoder-workers", shared, 180)
    set_active(port, auth, False)  # no new frames: the window can drain
    frames, stored = wait_all_stored(watcher, data_volume, since)
    doubled = {k: n for k, n in stored.items() if k in frames and n != 1}
    if doubled:
        raise CheckFailed(f"frames stored more than once with two workers: {list(doubled.items())[:5]}")
    by_worker = Counter(
        e["data"].get("worker")
        for _, e in watcher.events("/stored")
        if (e["data"]["capture_id"], e["data"]["label"]) in frames
    )
    if len(by_worker) < 2 or min(by_worker.values()) < len(frames) / 4:
        raise CheckFailed(f"the frames were not shared between the two workers: {dict(by_worker)}")
    set_active(port, auth, True)
    shares = ", ".join(f"{w}: {n}" for w, n in sorted(by_worker.items()))
    log(f"scale 2: {len(frames)} frames, each stored once ({shares})")
    return shares


def check_health(project: Project) -> dict[str, str]:
    """Every service's health check passes."""
    must = {
        "broker-1",
        "motor-sim-1",
        "recorder-1",
        "scheduler-1",
        "motor-gateway-1",
        "dashboard-1",
        "camera-service-1",
    }
    must |= {f"fake-camera-{i}-1" for i in range(4)} | {"encoder-worker-1", "encoder-worker-2"}

    def all_healthy():
        status = project.health()
        return status if all(status.get(s) == "healthy" for s in must) else None

    try:
        status = wait_for("the health checks", all_healthy, 60, 2)
    except CheckFailed:
        status = project.health()
        raise CheckFailed(f"not healthy: { {s: status.get(s) for s in must if status.get(s) != 'healthy'} }") from None
    log("health: " + ", ".join(f"{k} {v}" for k, v in sorted(status.items())))
    return status


def exec_in(container: str, *command: str, root: bool = False) -> subprocess.CompletedProcess:
    user = ["-u", "0"] if root else []
    return subprocess.run(["docker", "exec", *user, container, *command], capture_output=True, text=True, timeout=30)


def capabilities(container: str, root: bool) -> dict[str, int]:
    """CapEff, CapBnd, NoNewPrivs of a process started in the container (as root: uid 0 inside)."""
    done = exec_in(container, "cat", "/proc/self/status", root=root)
    if done.returncode != 0:
        raise CheckFailed(f"{container}: cat /proc/self/status: {done.stderr.strip()}")
    fields = dict(line.split(":", 1) for line in done.stdout.splitlines() if ":" in line)
    return {k: int(fields[k].strip(), 16 if k.startswith("Cap") else 10) for k in ("CapEff", "CapBnd", "NoNewPrivs")}


RAW_SOCKET = "import socket; socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(3)); print('opened')"


def check_confinement(project: Project) -> str:
    """Every running container as deploy/compose.yaml confines it, seen from inside: no capability even as
    root (so no raw socket to sniff the loopback bus), no privilege gained through exec, a root file system
    nobody can write, its memory and pids limits in force, and only its own credentials under /run/fgc."""
    resolved = json.loads(project.run("config", "--format", "json", timeout=60))["services"]
    checked = []
    for cid in project.run("ps", "-q").split():
        info = project.inspect(cid)
        service = info["Config"]["Labels"]["com.docker.compose.service"]
        name = info["Name"].lstrip("/")
        host = info["HostConfig"]
        if "ALL" not in (host.get("CapDrop") or []) or not host.get("ReadonlyRootfs"):
            raise CheckFailed(f"{name}: CapDrop {host.get('CapDrop')}, ReadonlyRootfs {host.get('ReadonlyRootfs')}")
        if not host.get("Memory") or not host.get("PidsLimit"):
            raise CheckFailed(f"{name}: no memory ({host.get('Memory')}) or pids ({host.get('PidsLimit')}) limit")
        for root in (False, True):
            caps = capabilities(cid, root)
            if caps["CapEff"] or caps["CapBnd"] or caps["NoNewPrivs"] != 1:
                raise CheckFailed(f"{name} ({'root' if root else 'its user'}): {caps}")
            if exec_in(cid, "touch", "/probe-read-only-root", root=root).returncode == 0:
                raise CheckFailed(f"{name}: the root file system is writable ({'root' if root else 'its user'})")
        if info["Config"]["Image"].startswith("fgc/python:"):
            raw = exec_in(cid, "python", "-c", RAW_SOCKET, root=True)
            if raw.returncode == 0 or "PermissionError" not in raw.stderr:
                raise CheckFailed(f"{name}: root opened a raw packet socket: {raw.stdout}{raw.stderr[-300:]}")
        own = {Path(s["target"]).name for s in resolved[service].get("secrets", []) if "/run/fgc/" in s["target"]}
        listing = exec_in(cid, "ls", "-A", "/run/fgc/credentials")
        seen = set(listing.stdout.split()) if listing.returncode == 0 else set()
        if seen != own:
            raise CheckFailed(f"{name}: /run/fgc/credentials holds {sorted(seen)}, its own are {sorted(own)}")
        checked.append(name)
    log(
        f"confinement: {len(checked)} containers: no capability (also as root: no raw socket), no-new-privileges,"
        " read-only root, memory and pids limits, only their own credentials"
    )
    return f"{len(checked)} containers"


def resource_use(project: Project) -> str:
    """Memory and pids of each container now, against its limit (docker stats): for docs/deploy.md."""
    ids = project.run("ps", "-q").split()
    out = docker("stats", "--no-stream", "--format", "{{.Name}} {{.MemUsage}} {{.PIDs}}", *ids, timeout=60)
    rows = []
    for line in out.splitlines():
        name, usage, _, limit, pids = line.split()
        rows.append(f"{name.removeprefix(project.name + '-')} {usage}/{limit} pids {pids}")
    log("resources: " + "; ".join(rows))
    return "; ".join(rows)


# ---- the run -------------------------------------------------------------------------------------------
def provision(workdir: Path, broker_port: int) -> dict[str, str]:
    """This run's own bus credentials (never run/credentials), staged for compose; the env to use them."""
    env = {
        **os.environ,
        "FGC_BROKER__CREDENTIALS_DIR": str(workdir / "credentials"),
        "FGC_COMPOSE_SECRETS": str(workdir / "secrets"),
        "FGC_BROKER_PORT": str(broker_port),
        "FGC_COMPOSE_EXTRA_VIEWERS": f"{WATCH_USER},{PROBE_USER}",
    }
    done = subprocess.run(["bash", str(REPO / "deploy" / "scripts" / "compose-secrets.sh")], env=env, text=True)
    if done.returncode != 0:
        raise CheckFailed("deploy/scripts/compose-secrets.sh failed")
    os.environ["FGC_TEST_COMPOSE_CREDENTIALS"] = env["FGC_BROKER__CREDENTIALS_DIR"]
    return {"FGC_COMPOSE_SECRETS": env["FGC_COMPOSE_SECRETS"]}


def main() -> int:
    net = camera_net()
    suffix = net.rsplit(".", 1)[1]
    ports = {"broker": free_port(), "motor": free_port(), "dashboard": free_port()}
    workdir = Path(tempfile.mkdtemp(prefix="fgc-test-compose-"))
    env = {
        "FGC_IMAGE_TAG": f"test-{suffix}",
        "FGC_BROKER_PORT": str(ports["broker"]),
        "FGC_SIM_CAMERA_NET": net,
        "FGC_MOTOR_SIM_PORT": str(ports["motor"]),
        "FGC_DASHBOARD_PORT": str(ports["dashboard"]),
    }
    project = Project(f"fgc-test{suffix}", env, [COMPOSE_FILE])
    log(f"project {project.name}: broker port {ports['broker']}, fake cameras {net}.1-4, tag {env['FGC_IMAGE_TAG']}")
    figures: dict[str, str] = {}
    watcher: Watcher | None = None
    started = time.monotonic()
    ok = False
    try:
        env.update(provision(workdir, ports["broker"]))
        credentials = workdir / "credentials"
        probe = login(credentials, PROBE_USER)
        if not camera_service_logs_in():
            log("the camera-service's source reads no broker credentials yet: it cannot log in, no frame will come")
        project.run("down", "-v", "--remove-orphans", timeout=120)  # leftovers of an interrupted run
        build_images(project, figures)
        log("up -d (sim profile) ...")
        up_started = time.monotonic()
        project.run("up", "-d", timeout=300)
        wait_for(
            "the broker (an MQTT round trip as a read-only user)", lambda: broker_answers(ports["broker"], probe), 60
        )
        topics = [f"fgc/{RIG}/camera/+/frame", f"fgc/{RIG}/image/+/stored"]
        watcher = Watcher(ports["broker"], topics, login(credentials, WATCH_USER))
        data_volume = project.volume_path("data")
        check_first_captures(project, watcher, up_started, figures)
        check_control(ports["broker"], probe)
        check_encoder_kill(project, watcher, data_volume)
        figures["dashboard /healthz"] = check_dashboard(ports["dashboard"])
        figures["recorder events (read-only mount)"] = str(check_readonly_store(project))
        figures["scale 2 (stored per worker)"] = check_scale(project, watcher, data_volume, ports["broker"], probe)
        check_health(project)
        figures["confinement"] = check_confinement(project)
        figures["memory, pids (now/limit)"] = resource_use(project)
        ok = True
    except CheckFailed as exc:
        log(f"FAILED: {exc}")
        for service in ("camera-service", "encoder-worker", "scheduler", "recorder", "motor-gateway", "dashboard"):
            print(project.logs(service, 25))
    finally:
        if watcher is not None:
            watcher.stop()
        log("down -v: containers, network and volumes removed; test images and credentials removed")
        try:
            project.run("down", "-v", "--remove-orphans", "--timeout", "20", timeout=180)
        except CheckFailed as exc:
            log(f"teardown: {exc}")
            ok = False
        for name in IMAGES:
            docker("image", "rm", ref(project, name), check=False)
        shutil.rmtree(workdir, ignore_errors=True)
    return report("test-compose", figures, started, ok)


if __name__ == "__main__":
    sys.exit(main())
