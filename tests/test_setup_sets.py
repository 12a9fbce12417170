"""`make run` installs only what the rig runs; development and `make test` get the rest.

deploy/scripts/setup.sh has two sets: `rig` (the broker, Aravis, the camera-service's build, a venv of
requirements/runtime.txt) and `dev` (+ the test lock, clang's tools, Chromium, ...). The Makefile picks
`rig` for the rig's own goals. Checked with `make -n`, the package lists, and setup.sh itself run into a
fresh venv: the rig set installs exactly the runtime lock (and fgc), nothing of the tests.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from importlib import metadata
from pathlib import Path

import pytest
from packaging.utils import canonicalize_name

from tests.compose.test_compose_files import setup_packages
from tests.test_requirements_locks import entries

REPO = Path(__file__).resolve().parents[1]
TEST_TOOLS = {"pytest", "ruff", "mypy", "playwright", "hypothesis", "schemathesis", "uv", "httpx"}


def setup_set(*goals: str) -> str:
    """The set `make <goals>` would pass to setup.sh, read from a dry run."""
    env = {k: v for k, v in os.environ.items() if k not in ("SETUP", "MAKEFLAGS", "MFLAGS")}
    done = subprocess.run(["make", "-n", *goals], cwd=REPO, capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    found = set(re.findall(r"deploy/scripts/setup\.sh (rig|dev)\b", done.stdout))
    assert len(found) == 1, f"make -n {' '.join(goals)}: {found or 'no setup.sh'}"
    return found.pop()


@pytest.mark.parametrize("goals", [("run",), ("install-systemd",), ("trace",), ("control",), ("captures",)])
def test_the_rigs_own_goals_install_the_rig_set(goals):
    assert setup_set(*goals) == "rig"


@pytest.mark.parametrize("goals", [("test",), ("lint",), ("build",), ("bench",), ("lock",), ("run", "test")])
def test_development_goals_install_the_dev_set(goals):
    assert setup_set(*goals) == "dev"


def test_the_rig_set_has_no_development_tool():
    rig, dev = setup_packages("RIG_PACKAGES"), setup_packages("DEV_PACKAGES")
    assert not rig & dev
    assert {"chromium", "clang-tidy", "clang-format", "libjxl-tools"} <= dev
    assert {"mosquitto", "aravis-tools", "libaravis-dev", "python3-venv"} <= rig
    assert not TEST_TOOLS & set(entries("runtime")), "a test tool in the runtime lock"
    assert set(entries("test")) >= TEST_TOOLS


@pytest.mark.timeout(900)  # a venv of 42 wheels (from pip's cache once make test's setup ran)
def test_setup_rig_into_a_fresh_venv_installs_the_runtime_lock_only(tmp_path):
    """setup.sh rig in a copy of the tree with no venv: the venv holds the runtime lock's versions, pip and
    setuptools of the build lock, fgc itself, and nothing else (no pytest, no Playwright)."""
    if shutil.which("dpkg-query") is None:
        pytest.skip("not Debian: setup.sh checks its packages with dpkg-query")
    for part in ("pyproject.toml", "requirements", "deploy/scripts", "services"):
        src, dst = REPO / part, tmp_path / part
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dst)
    env = {**os.environ, "PYTHON": shutil.which("python3") or "python3"}
    done = subprocess.run(
        ["bash", str(tmp_path / "deploy" / "scripts" / "setup.sh"), "rig"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    listed = subprocess.run(
        [str(tmp_path / ".venv" / "bin" / "python"), "-c",
         "from importlib import metadata; print('\\n'.join(f\"{d.metadata['Name']}=={d.version}\" "
         "for d in metadata.distributions()))"],
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    installed = {canonicalize_name(n): v for n, _, v in (line.partition("==") for line in listed)}
    wanted = {k: v for k, (v, _) in {**entries("runtime"), **entries("build")}.items()}
    assert installed.pop("fgc") == metadata.version("fgc")
    assert installed == wanted, {
        "not locked": sorted(set(installed) - set(wanted)),
        "missing": sorted(set(wanted) - set(installed)),
        "other version": sorted(k for k in set(installed) & set(wanted) if installed[k] != wanted[k]),
    }
