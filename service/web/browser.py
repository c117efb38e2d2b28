"""Driving the pages in a real headless Chromium (Debian's `chromium`, through Playwright): the
screenshots of `fidelity dashboard screenshot` and the browser tests share this."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from contracts.cli import Unavailable
from service.web.auth import PREFIX

VIEWPORT = {"width": 1440, "height": 900}


class BrowserUnavailable(Unavailable):
    """No Chromium or no Playwright on this machine."""


def chromium_path() -> str:
    """FIDELITY_CHROMIUM, else `chromium` on the PATH (the Debian package the Makefile installs)."""
    path = os.environ.get("FIDELITY_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(path).is_file():
        raise BrowserUnavailable(f"no Chromium at {path}: install Debian's chromium (`make system-deps`) "
                                 "or set FIDELITY_CHROMIUM")
    return path


def launch(playwright: Any) -> Any:
    """Headless Chromium; Playwright never downloads a browser of its own here."""
    return playwright.chromium.launch(executable_path=chromium_path(), headless=True)


def log_in(page: Any, base_url: str, token: str) -> None:
    """Through the login form, as a person would; the cookie it sets opens every page."""
    page.goto(f"{base_url}{PREFIX}/login")
    page.get_by_label("Dashboard token").fill(token)
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(f"{base_url}{PREFIX}")
