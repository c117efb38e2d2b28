"""`fidelity dashboard screenshot`: the fleet overview, one GPU's page and the tiers page of a
database (by default the one `fidelity demo` leaves in out/), as PNGs from headless Chromium."""

from __future__ import annotations

import argparse
import json
import secrets
import sys
from pathlib import Path

from contracts.cli import UsageError, writable_dir


def _pick_gpu(doc: dict) -> str:
    """The GPU whose settings changed most (the demo's mis-seeded ones), else the busiest."""
    gpus = [g for g in doc["gpus"] if g["sessions"]] or doc["gpus"]
    if not gpus:
        raise UsageError("the dashboard has no GPU: seed the database or run `fidelity demo` first")
    return max(gpus, key=lambda g: (len(g["changes"]), g["sessions"], g["profile"]))["profile"]


def _check_database(url: str) -> None:
    """A database the pages can read, or one line saying why not: checked before the server starts,
    whose own logs would otherwise fill the terminal with tracebacks."""
    from alembic.runtime.migration import MigrationContext
    from sqlalchemy.exc import SQLAlchemyError

    from service.cli import shown_url
    from service.db import make_engine

    engine = make_engine(url)
    try:
        with engine.connect() as c:
            revision = MigrationContext.configure(c).get_current_revision()
    except SQLAlchemyError as exc:
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        raise UsageError(f"--database-url {shown_url(url)}: cannot read the database ({reason})") from None
    finally:
        engine.dispose()
    if revision is None:
        raise UsageError(f"--database-url {shown_url(url)}: not a migrated fidelity database (no schema); "
                         f"run `fidelity db upgrade` or `fidelity demo` first")


def cmd_screenshot(args: argparse.Namespace) -> int:
    import httpx

    from service.app import create_app
    from service.background import BackgroundServer, free_port
    from service.cli import shown_url
    from service.config import ServiceSettings
    from service.web.auth import PREFIX, page_token
    from service.web.browser import VIEWPORT, BrowserUnavailable, launch, log_in

    url = args.database_url
    if url.startswith("sqlite:///") and not Path(url.removeprefix("sqlite:///")).is_file():
        raise UsageError(f"--database-url {url}: no such database; run `fidelity demo` first")
    out = writable_dir(Path(args.out), "--out")
    _check_database(url)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise BrowserUnavailable("needs Playwright (pip install 'fidelity[dev]')") from exc
    cfg = ServiceSettings(database_url=url, admin_token=secrets.token_urlsafe(24), recompute_interval_s=0)
    token = page_token(cfg)
    written = []
    with BackgroundServer(create_app(cfg), free_port()) as srv:
        answer = httpx.get(f"{srv.url}/v1/dashboard", timeout=30, headers={"Authorization": f"Bearer {token}"})
        if answer.status_code != 200:  # e.g. a schema older than the service's
            raise UsageError(f"--database-url {shown_url(url)}: the service answered {answer.status_code} to "
                             f"GET /v1/dashboard; is it a migrated fidelity database (`fidelity db upgrade`)?")
        doc = answer.json()
        gpu = args.gpu or _pick_gpu(doc)
        if gpu not in {g["profile"] for g in doc["gpus"]}:
            raise UsageError(f"--gpu {gpu}: not in the dashboard")
        # no browser: BrowserUnavailable, which the console script turns into one line and exit 1
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_context(viewport=VIEWPORT).new_page()
            log_in(page, srv.url, token)
            for name, path in (("fleet", ""), (f"gpu-{gpu}", f"/gpus/{gpu}"), ("tiers", "/tiers")):
                page.goto(f"{srv.url}{PREFIX}{path}")
                target = out / f"dashboard-{name}.png"
                page.screenshot(path=str(target), full_page=True)
                written.append(target)
            browser.close()
    if args.json:
        shots = {name: str(path) for name, path in zip(("fleet", "gpu", "tiers"), written, strict=True)}
        sys.stdout.write(json.dumps({"gpu": gpu, "screenshots": shots}, indent=2) + "\n")
    else:
        for p in written:
            print(f"wrote {p}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("dashboard", help="the dashboard's web pages")
    dsub = p.add_subparsers(dest="dashboard_command", metavar="ACTION", required=True)
    s = dsub.add_parser("screenshot", help="PNGs of the fleet overview, one GPU's page and the tiers page "
                                           "(headless Chromium)")
    s.add_argument("--database-url", default="sqlite:///out/demo.sqlite3",
                   help="the database to show (default sqlite:///out/demo.sqlite3, what `fidelity demo` "
                        "writes)")
    s.add_argument("--out", default="out", help="folder for dashboard-*.png (default out)")
    s.add_argument("--gpu", default=None, help="the GPU page to take (default: the GPU changed most)")
    s.add_argument("--json", action="store_true",
                   help="print the GPU and the files written as one JSON document")
    s.set_defaults(func=cmd_screenshot)
