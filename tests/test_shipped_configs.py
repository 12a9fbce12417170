"""The shipped rig files stay valid for every service that reads them (they cannot rot silently)."""

from __future__ import annotations

import subprocess
import tomllib
from pathlib import Path

import pytest

from encoder_worker.config import EncoderWorkerSettings
from fgc_common.config import load_config
from fgc_contracts.camera_config import CameraServiceSettings
from motor_gateway.config import MotorGatewaySettings
from motor_sim.config import MotorSimSettings
from recorder.config import RecorderSettings
from scheduler.config import SchedulerSettings

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
CAMERA_BINARY = REPO / "build" / "camera_service" / "fgc-camera-service"
CAMERA_ASSETS = REPO / "services" / "camera_service" / "tests" / "assets"
MODELS = {
    "camera_service": CameraServiceSettings,
    "motor_gateway": MotorGatewaySettings,
    "motor_sim": MotorSimSettings,
    "scheduler": SchedulerSettings,
    "encoder_worker": EncoderWorkerSettings,
    "recorder": RecorderSettings,
}


@pytest.mark.parametrize("name", ["sim.toml", "rig.example.toml"])
def test_every_python_service_table_validates(name):
    path = CONFIG / name
    tables = tomllib.loads(path.read_text())
    checked = 0
    for table, model in MODELS.items():
        if table not in tables:
            assert name != "sim.toml", f"sim.toml must configure {table}"
            continue
        cfg = load_config(table, model, path)
        assert cfg.table == table
        checked += 1
    assert checked >= 5


def test_the_example_rig_differs_from_the_simulation_where_it_matters():
    rig = tomllib.loads((CONFIG / "rig.example.toml").read_text())
    assert "motor_sim" not in rig
    assert not rig["motor_gateway"]["port"].startswith("run/")
    assert all(not c["device_id"].startswith("127.") for c in rig["camera_service"]["cameras"])


def check_config(path: Path) -> subprocess.CompletedProcess:
    if not CAMERA_BINARY.exists():
        pytest.skip(f"{CAMERA_BINARY} not built (make build)")
    return subprocess.run(
        [str(CAMERA_BINARY), "--config", str(path), "--check-config"], capture_output=True, text=True, timeout=30
    )


@pytest.mark.parametrize("name", ["sim.toml", "rig.example.toml"])
def test_the_camera_service_accepts_the_shipped_configs(name):
    r = check_config(CONFIG / name)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "valid" in r.stdout


@pytest.mark.parametrize(
    "asset, needles",
    [
        ("bad_unknown_camera_key.toml", ["[camera_service] cameras[0].exposure = 2000.0: unknown key"]),
        ("bad_unknown_service_key.toml", ['[camera_service] spool_directory = "run/spool": unknown key']),
        ("bad_pixel_format.toml", ['cameras[0].pixel_format = "Mono12"']),
        ("bad_width_type.toml", ['cameras[0].width = "640"']),
        ("bad_packet_size.toml", ["cameras[0].packet_size = 65000"]),
        ("bad_stream_buffers.toml", ["[camera_service] stream_buffers = 0: must be an integer in [1, 64]"]),
        ("bad_packet_socket.toml", ['[camera_service] packet_socket = "no"']),
        ("bad_label_cmd.toml", ['cameras[0].label = "cmd"', '"cmd" is reserved']),
        ("bad_five_cameras.toml", ["[camera_service] cameras = [5 entries]: must be an array of 1 to 4 entries"]),
        ("bad_no_cameras.toml", ["[camera_service] cameras: is required"]),
        ("bad_duplicate_label.toml", ['camera_service.cameras[1].label = "cam0"', "duplicate label"]),
        ("bad_syntax.toml", ["TOML"]),
    ],
)
def test_the_camera_service_names_table_and_key_of_every_problem(asset, needles):
    r = check_config(CAMERA_ASSETS / asset)
    assert r.returncode == 2, r.stdout + r.stderr
    for needle in needles:
        assert needle in r.stdout, r.stdout


def test_check_config_lists_every_problem_not_only_the_first(tmp_path):
    path = tmp_path / "many.toml"
    text = (CONFIG / "sim.toml").read_text()
    text = text.replace('name = "rig1"', 'name = "rig 1"').replace("port = 1883", "port = 0")
    text = text.replace('format = "text"', 'format = "xml"')
    assert 'name = "rig 1"' in text and "port = 0" in text and 'format = "xml"' in text
    path.write_text(text)
    r = check_config(path)
    assert r.returncode == 2
    for needle in ('[rig] name = "rig 1"', "[broker] port = 0", '[logging] format = "xml"'):
        assert needle in r.stdout, r.stdout


def test_the_python_camera_service_model_rejects_what_the_cpp_rejects():
    from fgc_common.config import ConfigError, load_config

    for asset in (
        "bad_unknown_camera_key.toml",
        "bad_width_type.toml",
        "bad_duplicate_label.toml",
        "bad_label_cmd.toml",
        "bad_stream_buffers.toml",
        "bad_packet_socket.toml",
    ):
        with pytest.raises(ConfigError):
            load_config("camera_service", CameraServiceSettings, CAMERA_ASSETS / asset)


def test_the_camera_service_stream_keys_default_to_four_buffers_and_a_udp_socket(tmp_path):
    """[camera_service] stream_buffers / packet_socket: the Python model and the C++ agree on defaults and range."""
    from fgc_common.config import ConfigError, load_config

    base = (CAMERA_ASSETS / "bad_stream_buffers.toml").read_text().replace("stream_buffers = 0\n", "")
    path = tmp_path / "rig.toml"
    path.write_text(base)
    cfg = load_config("camera_service", CameraServiceSettings, path)
    assert (cfg.service.stream_buffers, cfg.service.packet_socket) == (4, False)
    for good in ("stream_buffers = 1", "stream_buffers = 64", "packet_socket = true"):
        path.write_text(base.replace("[camera_service]\n", f"[camera_service]\n{good}\n"))
        load_config("camera_service", CameraServiceSettings, path)
        assert check_config(path).returncode == 0, good
    for bad in ("stream_buffers = 65", 'stream_buffers = "2"', "packet_socket = 1"):
        path.write_text(base.replace("[camera_service]\n", f"[camera_service]\n{bad}\n"))
        with pytest.raises(ConfigError):
            load_config("camera_service", CameraServiceSettings, path)
        r = check_config(path)
        assert r.returncode == 2 and bad.split(" =")[0] in r.stdout, r.stdout
