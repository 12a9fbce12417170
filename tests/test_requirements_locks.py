"""The hash-locked requirements/*.txt match pyproject.toml, and the venv runs exactly what they lock.

Offline: the stamp of each lock (the digest of the pyproject.toml lists it was compiled from, written by
deploy/scripts/lock.py) against today's lists; every entry an exact pin with hashes; every requirement
of pyproject.toml satisfied by its pin; the test lock carries the runtime lock's pins unchanged; and,
from the installed distributions' own metadata, the lock is the closure of pyproject.toml's lists (no
package missing, none left over) and every locked version is the one installed.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from importlib import metadata
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fgc_lock", REPO / "deploy" / "scripts" / "lock.py")
assert _spec and _spec.loader
lock = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lock)

INPUTS = lock.inputs()
NAMES = sorted(INPUTS)
# the locks whose packages every dev venv holds; the site's set is installed by make site-setup only, and
# tests/fleet/test_site_lock.py holds the venv to it there
INSTALLED = [n for n in NAMES if n != "site"]
# name[extras]==version [; marker]: an exact pin, nothing else
PIN = re.compile(
    r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)(?:\[[^]]*\])?==(?P<version>[^\s;\\]+)\s*(?:;\s*(?P<marker>.+))?$"
)


def entries(name: str) -> dict[str, tuple[str, set[str]]]:
    """canonical name -> (version, hashes) of one lock file, with pip's line continuations joined."""
    text = lock.lock_path(name).read_text()
    logical = re.sub(r"\\\n", " ", text)
    found: dict[str, tuple[str, set[str]]] = {}
    for line in logical.splitlines():
        line = line.split(" #", 1)[0].strip()
        if not line or line.startswith("#"):
            continue
        hashes = set(re.findall(r"--hash=(sha256:[0-9a-f]{64})", line))
        spec = re.sub(r"--hash=\S+", "", line).strip()
        match = PIN.match(spec)
        assert match, f"{name}.txt: not an exact pin: {spec!r}"
        assert hashes, f"{name}.txt: {spec} has no --hash (pip --require-hashes would refuse the file)"
        key = canonicalize_name(match["name"])
        assert key not in found, f"{name}.txt pins {key} twice"
        found[key] = (match["version"], hashes)
    return found


@pytest.mark.parametrize("name", NAMES)
def test_each_lock_was_compiled_from_todays_pyproject(name):
    path = lock.lock_path(name)
    assert path.exists(), f"{path.relative_to(REPO)} missing: make lock"
    assert lock.stamp_of(path.read_text()) == lock.digest(INPUTS[name]), (
        f"{path.relative_to(REPO)} was compiled from other pyproject.toml lists than today's: run make lock"
    )


@pytest.mark.parametrize("name", NAMES)
def test_every_requirement_of_pyproject_is_pinned_within_its_bounds(name):
    pins = entries(name)
    env = {**default_environment(), "python_version": lock.PYTHON_VERSION, "sys_platform": lock.PLATFORM}
    for text in INPUTS[name]:
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        key = canonicalize_name(req.name)
        assert key in pins, f"{name}.txt has no pin of {req.name} (pyproject.toml: {text}): make lock"
        version = pins[key][0]
        assert req.specifier.contains(version, prereleases=True), f"{name}.txt: {key}=={version} is outside {text}"


def test_the_tests_run_the_rigs_versions():
    runtime, test = entries("runtime"), entries("test")
    assert set(runtime) <= set(test)
    moved = {k: (runtime[k][0], test[k][0]) for k in runtime if runtime[k] != test[k]}
    assert not moved, f"test.txt pins other versions (or files) than runtime.txt: {moved}"


def test_the_site_set_keeps_the_test_locks_pins():
    site, test = entries("site"), entries("test")
    assert site, "site.txt pins nothing"
    moved = {k: (site[k][0], test[k][0]) for k in set(site) & set(test) if site[k] != test[k]}
    assert not moved, f"site.txt pins other versions (or files) than test.txt: {moved}"


def closure(requirements: list[str]) -> set[str]:
    """Every distribution these requirements pull in here, from the installed packages' own metadata."""
    env = default_environment()
    seen: set[tuple[str, str]] = set()
    todo = [(Requirement(r), "") for r in requirements]
    names: set[str] = set()
    while todo:
        req, extra = todo.pop()
        if req.marker is not None and not req.marker.evaluate({**env, "extra": extra}):
            continue
        key = canonicalize_name(req.name)
        for wanted in [""] + sorted(req.extras):
            if (key, wanted) in seen:
                continue
            seen.add((key, wanted))
            names.add(key)
            todo += [(Requirement(r), wanted) for r in metadata.distribution(key).requires or []]
    return names


@pytest.fixture(scope="module")
def installed_from_the_locks():
    if sys.version_info[:2] != tuple(map(int, lock.PYTHON_VERSION.split("."))):
        pytest.skip(f"the locks are for Python {lock.PYTHON_VERSION}; this venv runs {sys.version.split()[0]}")
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()}
    pinned = {**entries("build"), **entries("test")}
    behind = {k: (v, installed.get(k)) for k, (v, _) in pinned.items() if installed.get(k) != v}
    assert not behind, f"the venv does not run the locks (pinned, installed): {behind}; make setup SETUP=dev"


@pytest.mark.parametrize("name", INSTALLED)
def test_each_lock_is_exactly_what_its_lists_pull_in(name, installed_from_the_locks):
    needed = closure(INPUTS[name]) - {"fgc"}
    locked = set(entries(name))
    assert not needed - locked, f"{name}.txt lacks {sorted(needed - locked)}: make lock"
    assert not locked - needed, f"{name}.txt pins what nothing needs: {sorted(locked - needed)}: make lock"
