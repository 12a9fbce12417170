"""Debian's Chromium through Playwright, launched one way for every browser test: headless with the flags
that keep it off the network and away from its own updates (never `playwright install`, never a
downloaded browser)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def launch(playwright: Any, env: dict[str, str] | None = None) -> Any:
    """A Browser of a running sync_playwright(); env: the browser's environment (e.g. a HOME with an NSS db)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS, env=env)


@contextmanager
def chromium() -> Iterator[Any]:
    """A Browser for a module's tests, closed afterwards."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = launch(p)
        try:
            yield browser
        finally:
            browser.close()
