"""The site's Python set (requirements/site.txt, `make lock`) is what make site-setup installed: every pin
at its locked version, and the lock exactly the closure of pyproject.toml's `site` extra."""

from __future__ import annotations

from importlib import metadata

from packaging.utils import canonicalize_name

from tests.test_requirements_locks import INPUTS, closure, entries


def test_the_venv_runs_the_site_lock():
    pins = entries("site")
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()}
    behind = {k: (v, installed.get(k)) for k, (v, _) in pins.items() if installed.get(k) != v}
    assert not behind, f"the venv does not run requirements/site.txt (pinned, installed): {behind}; make site-setup"


def test_the_site_lock_is_exactly_what_the_site_extra_pulls_in():
    needed, locked = closure(INPUTS["site"]), set(entries("site"))
    assert not needed - locked, f"site.txt lacks {sorted(needed - locked)}: make lock"
    assert not locked - needed, f"site.txt pins what nothing needs: {sorted(locked - needed)}: make lock"
