"""The dashboard pages in a real headless Chromium (Debian's, through Playwright) against a real
`fidelity serve` on loopback with reports posted over HTTP, a policy run and an override.

Each page's numbers are read from the DOM and compared with `GET /v1/dashboard`; sorting and
filters are driven by mouse and keyboard, with and without the script; every page is checked for
console errors, requests to any other host, labelled tables and controls, and text contrast, and
leaves a screenshot in the test's tmp folder. One server and one browser serve the whole module
(SQLite: the pages read `dashboard.build`, whose PostgreSQL results test_service_api checks)."""

from __future__ import annotations

import json
import random
import sqlite3
import subprocess
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

import httpx
import pytest
from playwright.sync_api import sync_playwright

from device_profiles import load_profiles
from service.db import upgrade
from service.web.browser import VIEWPORT, launch, log_in

from .servers import (
    ADMIN_TOKEN,
    API_KEY,
    FIDELITY,
    HTTP,
    Server,
    base_env,
    seed_database,
    session_report,
    set_settings,
    vitals_fields,
    warm,
)

DASH_TOKEN = "dash-token-0123456789"
VENDOR = {p.id: p.vendor for p in load_profiles()}
# (profile, sessions, FPS as a share of the target): adreno-540 (seeded medium) misses and is stepped down
PLAYED = [("adreno-530", 8, (0.99, 1.03)), ("adreno-540", 8, (0.6, 0.9)), ("apple-a13", 6, (0.98, 1.02)),
          ("mali-g71mp8", 8, (0.95, 1.01)), ("powervr-ge8320", 5, (0.9, 1.02)), ("tegra-k1", 4, (0.99, 1.0))]
OVERRIDDEN = "mali-g71mp8"
# an admin's rollout of a tier too high: its canary installs leave the tier, the policy run reverts it
ROLLOUT_GPU, ROLLOUT_INSTALLS = "adreno-618", 40
# a registered release with reports of its own: (profile, sessions), too few installs for a policy step
RELEASE, RELEASE_PLAYED = "2.0.0", [("adreno-530", 3), ("apple-a13", 2)]
LADDER = ["very-low", "low", "medium", "high", "ultra"]  # the game's tiers, lowest first
# a GPU whose sessions are known slow (Android vitals): 3 of its 4 judged sessions have 40 % of the
# frames after their first minute slow, one 10 %; one more report carries no first minute (not judged)
SLOW_GPU, SLOW_SHARES = "adreno-506", (0.4, 0.4, 0.1, 0.4)


@pytest.fixture(scope="module")
def site(database_url: str) -> Iterator[tuple[Server, dict]]:
    """The real server on each backend (conftest's `database_url`), seeded and played."""
    url = database_url
    seed_database(url)
    set_settings(url, ROLLOUT_GPU, "medium", 30)
    set_settings(url, SLOW_GPU, "low", 30)
    srv = Server(url, base_env(FIDELITY_DASHBOARD_TOKEN=DASH_TOKEN))
    srv.start()
    try:
        rng = random.Random(16)
        admin = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            # registered first: its reports are then its own (not every release's), as in the demo
            assert c.put(f"/v1/admin/releases/{RELEASE}", headers=admin, json={"note": "test"}).is_success
            reports, rel_rng = [], random.Random(20)
            for profile, n in RELEASE_PLAYED:
                s = c.get("/v1/settings", params={"gpu": profile, "app_version": RELEASE}).json()
                reports += [session_report(f"rel-{profile}-{i}", s, gpu=profile, app_version=RELEASE,
                                           install_id=f"rel-{profile}-{i % 2}",
                                           avg_fps=round(s["target_fps"] * rel_rng.uniform(0.97, 1.01), 2))
                            for i in range(n)]
            for profile, n, (lo, hi) in PLAYED:
                s = c.get("/v1/settings", params={"gpu": profile}).json()
                for i in range(n):
                    start = 95.0 - rng.uniform(0, 10)
                    reports.append(session_report(
                        f"{profile}-{i}", install_id=f"{profile}-inst-{i % 4}", gpu=profile, tier=s["tier"],
                        settings_version=s["settings_version"], target_fps=s["target_fps"],
                        avg_fps=round(s["target_fps"] * rng.uniform(lo, hi), 2),
                        battery_start_pct=start, battery_end_pct=start - rng.uniform(3, 8),
                        charging=profile == "tegra-k1" and i == 0))
            s = c.get("/v1/settings", params={"gpu": SLOW_GPU}).json()
            reports += [session_report(f"slow-{i}", s, gpu=SLOW_GPU, install_id=f"slow-{i}",
                                       **vitals_fields(s["target_fps"], 600.0, share))
                        for i, share in enumerate(SLOW_SHARES)]
            reports.append(session_report("slow-old", s, gpu=SLOW_GPU, install_id="slow-old"))
            plan = {"ramp": [0.5, 1.0], "horizon_installs": 10, "min_installs_per_arm": 3}  # ~20 per arm
            # the canary goes to installs known before the rollout starts: these have played
            warm(str(c.base_url).rstrip("/"), ROLLOUT_GPU, [f"ro-{i}" for i in range(ROLLOUT_INSTALLS)])
            assert c.post(f"/v1/admin/gpus/{ROLLOUT_GPU}/rollouts", headers=admin,
                          json={"tier": "ultra", "reason": "two tiers up", "plan": plan}).status_code == 201
            for i in range(ROLLOUT_INSTALLS):
                sv = c.get("/v1/settings", params={"gpu": ROLLOUT_GPU, "install_id": f"ro-{i}"}).json()
                canary = sv["rollout"]["arm"] == "canary"
                reports.append(session_report(
                    f"ro-{i}", sv, gpu=ROLLOUT_GPU, install_id=f"ro-{i}",
                    avg_fps=round(sv["target_fps"] * (0.6 if canary else 1.0), 2),
                    final_tier="medium"))
            assert c.post("/v1/analytics/sessions", json={"sessions": reports},
                          headers={"X-Api-Key": API_KEY}).status_code == 200
            assert c.post("/v1/admin/recompute", headers=admin).status_code == 200
            pin = {"tier": "low", "target_fps": 30, "reason": "thermal complaints"}
            assert c.put(f"/v1/admin/gpus/{OVERRIDDEN}/settings", headers=admin, json=pin).status_code == 200
            _age(url, "tegra-k1", days=10)  # outside the 7-day window
            doc = c.get("/v1/dashboard", headers={"Authorization": f"Bearer {DASH_TOKEN}"}).json()
        yield srv, doc
    finally:
        srv.stop()


def _age(url: str, profile: str, days: float) -> None:
    from sqlalchemy import update

    from service.db import make_engine
    from service.store.partitions import ensure_partitions, is_partitioned
    from service.tables import RollupDaily, SessionReport

    then = datetime.now(UTC) - timedelta(days=days)
    engine = make_engine(url)
    with engine.begin() as conn:  # the raw reports and the daily rollups the dashboard reads
        if is_partitioned(conn):  # PostgreSQL's daily partitions are made ahead, not behind
            ensure_partitions(conn, then.date(), then.date())
        conn.execute(update(SessionReport).where(SessionReport.profile_id == profile).values(received_at=then))
        conn.execute(update(RollupDaily).where(RollupDaily.profile_id == profile).values(day=then.date()))
    engine.dispose()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with sync_playwright() as pw:
        b = launch(pw)
        yield b
        b.close()


@pytest.fixture(scope="module")
def logged_in(site: tuple[Server, dict], browser: Any) -> dict:
    """The login form once per module; the storage state (its cookie) opens every later page."""
    ctx = browser.new_context()
    page = ctx.new_page()
    log_in(page, site[0].url, DASH_TOKEN)
    state = ctx.storage_state()
    ctx.close()
    return state


@pytest.fixture
def open_page(site: tuple[Server, dict], browser: Any, logged_in: dict) -> Iterator[Callable[..., Any]]:
    """Pages of a fresh logged-in context; after the test, no console error and no request to
    any host but the server, on every page the test opened."""
    base = site[0].url
    contexts, errors, foreign = [], [], []

    def make(js: bool = True) -> Any:
        ctx = browser.new_context(storage_state=logged_in, viewport=VIEWPORT, java_script_enabled=js)
        contexts.append(ctx)
        page = ctx.new_page()
        page.on("console", lambda m: m.type == "error" and errors.append(f"{page.url}: {m.text}"))
        page.on("pageerror", lambda e: errors.append(f"{page.url}: {e}"))
        page.on("request", lambda r: None if r.url.startswith((base + "/", "data:")) else foreign.append(r.url))
        return page

    yield make
    for ctx in contexts:
        ctx.close()
    assert not errors, errors
    assert not foreign, foreign


FIELDS = "els => els.map(e => [e.dataset.field, e.textContent.trim()])"


def _num(text: str) -> float | None:
    return None if "no data yet" in text else float(text.replace(",", ""))


def _rows(page: Any) -> list[dict]:
    return page.eval_on_selector_all("#fleet tbody tr", """rows => rows.map(r => ({
        profile: r.dataset.profile, hidden: r.hidden,
        cells: Object.fromEntries([...r.querySelectorAll('[data-field]')]
                                  .map(c => [c.dataset.field, c.textContent.trim()]))}))""")


def _visible(page: Any) -> list[str]:
    return [r["profile"] for r in _rows(page) if not r["hidden"]]


def _expected_order(doc: dict, key: Callable[[dict], Any], desc: bool,
                    keep: Callable[[dict], bool]) -> list[str]:
    """The order the pages promise: by value, ties by profile id, GPUs without a value last."""
    gpus = [g for g in doc["gpus"] if keep(g)]
    present = sorted((g for g in gpus if key(g) is not None), key=lambda g: g["profile"])
    present.sort(key=key, reverse=desc)
    return [g["profile"] for g in present] + sorted(g["profile"] for g in gpus if key(g) is None)


def _reported(g: dict) -> bool:
    """A GPU the fleet lists by default: one with reports in the window (the others wait behind a link)."""
    return g["sessions"] > 0


def _tab_to(page: Any, element_id: str) -> None:
    for _ in range(60):
        page.keyboard.press("Tab")
        if page.evaluate("document.activeElement.id") == element_id:
            return
    raise AssertionError(f"#{element_id} is not reachable with Tab")


def _shot(page: Any, path: Path) -> None:
    page.screenshot(path=str(path), full_page=True)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_fleet_numbers_are_the_json(site: tuple[Server, dict], open_page: Callable[..., Any],
                                    tmp_path: Path) -> None:
    srv, doc = site
    page = open_page()
    page.goto(f"{srv.url}/dashboard")
    rows = {r["profile"]: r["cells"] for r in _rows(page)}
    assert set(rows) == {g["profile"] for g in doc["gpus"]} and len(rows) == len(doc["gpus"])
    for g in doc["gpus"]:
        c = rows[g["profile"]]
        assert c["profile"].startswith(g["profile"])
        assert c["vendor"] == VENDOR[g["profile"]]
        assert c["tier"] == g["tier"]
        assert _num(c["target_fps"]) == g["target_fps"]
        assert _num(c["on_target_pct"]) == g["on_target_pct"]
        assert _num(c["fps_median"]) == g["fps"]["median"]
        assert _num(c["fps_p10"]) == g["fps"]["p10"]
        assert _num(c["drain_mean"]) == g["battery_drain_pct_per_h"]["mean"]
        assert _num(c["sessions"]) == g["sessions"] and _num(c["devices"]) == g["install_days"]
        assert _num(c["frame_p90_ms"]) == g["frame_time_ms"]["p90"]  # issue 14's frame-time percentiles
    kpis = page.eval_on_selector_all(".kpi-value", FIELDS)
    t = doc["totals"]  # the page's "installs" are the JSON's install_days
    assert {k: _num(v) for k, v in kpis} == {
        "totals.sessions": t["sessions"], "totals.devices": t["install_days"], "totals.gpus": t["gpus"],
        "totals.on_target_pct": t["on_target_pct"], "totals.held_tier_pct": t["held_tier_pct"],
        "totals.slow_session_pct": t["slow_session_pct"]}
    played = {g["profile"] for g in doc["gpus"] if g["sessions"]}
    assert played == {p for p, _, _ in PLAYED} | {ROLLOUT_GPU, SLOW_GPU}
    # "installs" are install-days, and the page says so (not distinct installs)
    header = page.locator('#fleet th[data-key="devices"] a')
    assert header.text_content() == "Install-days" and "Not distinct installs" in header.get_attribute("title")
    badges = page.eval_on_selector_all("#fleet tbody tr", """rows => Object.fromEntries(rows.map(r =>
        [r.dataset.profile, [...r.querySelectorAll('.badge')].map(b => b.className.split('-').pop())]))""")
    assert "override" in badges[OVERRIDDEN]
    assert "changed" in badges["adreno-540"]  # the policy stepped it down
    _shot(page, tmp_path / "fleet.png")


def test_fleet_sorts_and_filters_in_place_by_mouse_and_keyboard(site: tuple[Server, dict],
                                                                open_page: Callable[..., Any]) -> None:
    srv, doc = site
    page = open_page()
    page.goto(f"{srv.url}/dashboard?sort=profile&reports=all")  # every GPU, those without reports too
    page.evaluate("window.notReloaded = true")  # the script sorts in place: the page stays
    header = page.locator('#fleet th[data-key="on_target_pct"]')
    header.get_by_role("link").click()
    assert header.get_attribute("aria-sort") == "ascending"
    every = lambda g: True  # noqa: E731
    assert _visible(page) == _expected_order(doc, lambda g: g["on_target_pct"], False, every)
    header.get_by_role("link").click()
    assert header.get_attribute("aria-sort") == "descending"
    desc = _visible(page)
    assert desc == _expected_order(doc, lambda g: g["on_target_pct"], True, every)
    assert desc[0] != _expected_order(doc, lambda g: g["on_target_pct"], False, every)[0]
    assert parse_qs(urlparse(page.url).query) == {"sort": ["on_target_pct"], "dir": ["desc"],
                                                  "reports": ["all"]}
    assert page.evaluate("window.notReloaded") is True
    # tiers in the ladder's order, not the alphabet's (high, low, medium, ultra, very-low)
    tiers = page.locator('#fleet th[data-key="tier"]')
    rank = lambda g: None if g["tier"] is None else LADDER.index(g["tier"])  # noqa: E731
    tiers.get_by_role("link").click()
    by_ladder = _expected_order(doc, rank, False, every)
    assert _visible(page) == by_ladder
    shown = [g["tier"] for p in by_ladder for g in doc["gpus"] if g["profile"] == p and g["tier"]]
    assert shown == sorted(shown, key=LADDER.index) != sorted(shown)
    tiers.get_by_role("link").click()
    assert _visible(page) == _expected_order(doc, rank, True, every)
    assert page.evaluate("window.notReloaded") is True

    # the filters by keyboard alone: Tab to each control, arrows to choose
    def tab_to(element_id: str) -> None:
        _tab_to(page, element_id)

    page.goto(f"{srv.url}/dashboard?reports=all")
    page.evaluate("window.notReloaded = true")
    tab_to("f-vendor")
    while page.eval_on_selector("#f-vendor", "s => s.value") != "Arm":
        page.keyboard.press("ArrowDown")
    arm = [g["profile"] for g in doc["gpus"] if VENDOR[g["profile"]] == "Arm"]
    assert sorted(_visible(page)) == sorted(arm) and 0 < len(arm) < len(doc["gpus"])
    assert page.locator("[data-count]").text_content() == f"{len(arm)} of {len(doc['gpus'])}"
    tab_to("f-tier")
    while page.eval_on_selector("#f-tier", "s => s.value") != "low":
        page.keyboard.press("ArrowDown")
    arm_low = [g["profile"] for g in doc["gpus"] if VENDOR[g["profile"]] == "Arm" and g["tier"] == "low"]
    assert OVERRIDDEN in arm_low and len(arm_low) < len(arm)  # the second filter narrows the first
    assert sorted(_visible(page)) == sorted(arm_low)
    assert parse_qs(urlparse(page.url).query) == {"vendor": ["Arm"], "tier": ["low"], "reports": ["all"]}
    assert page.evaluate("window.notReloaded") is True
    page.reload()  # the address bar holds the filters: the server applies them
    assert sorted(_visible(page)) == sorted(arm_low)


def test_fleet_without_javascript(site: tuple[Server, dict], open_page: Callable[..., Any]) -> None:
    srv, doc = site
    page = open_page(js=False)
    page.goto(f"{srv.url}/dashboard?vendor=Qualcomm&sort=sessions&dir=desc")
    qualcomm = lambda g: VENDOR[g["profile"]] == "Qualcomm" and _reported(g)  # noqa: E731
    assert _visible(page) == _expected_order(doc, lambda g: g["sessions"], True, qualcomm)
    page.focus("#f-tier")
    page.keyboard.press("ArrowDown")  # the first tier served
    tier = page.eval_on_selector("#f-tier", "s => s.value")
    page.keyboard.press("Tab")  # the app-version select (a release is registered), then Apply
    assert page.evaluate("document.activeElement.id") == "f-app"
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.textContent") == "Apply"
    with page.expect_navigation():
        page.keyboard.press("Enter")
    q = parse_qs(urlparse(page.url).query)
    assert q["vendor"] == ["Qualcomm"] and q["tier"] == [tier] and q["sort"] == ["sessions"]
    assert _visible(page) == _expected_order(doc, lambda g: g["sessions"], True,
                                             lambda g: qualcomm(g) and g["tier"] == tier)
    with page.expect_navigation():
        page.locator('#fleet th[data-key="fps_p10"]').get_by_role("link").click()
    assert _visible(page) == _expected_order(doc, lambda g: g["fps"]["p10"], False,
                                             lambda g: qualcomm(g) and g["tier"] == tier)


def test_fleet_filtered_on_a_release_is_the_json_of_that_release(site: tuple[Server, dict],
                                                                  open_page: Callable[..., Any]) -> None:
    srv, doc = site
    rel = HTTP.get(f"{srv.url}/v1/dashboard", params={"app_version": RELEASE}, timeout=30,
                    headers={"Authorization": f"Bearer {DASH_TOKEN}"}).json()
    assert rel["totals"]["sessions"] == sum(n for _, n in RELEASE_PLAYED) < doc["totals"]["sessions"]
    page = open_page()
    page.goto(f"{srv.url}/dashboard")
    _tab_to(page, "f-app")
    while page.eval_on_selector("#f-app", "s => s.value") != RELEASE:
        page.keyboard.press("ArrowDown")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.textContent") == "Apply"
    with page.expect_navigation():
        page.keyboard.press("Enter")
    assert parse_qs(urlparse(page.url).query)["app_version"] == [RELEASE]
    assert page.eval_on_selector("#f-app", "s => s.value") == RELEASE  # the choice stays shown
    assert f"release {RELEASE}" in page.locator("#scope").text_content()
    t = rel["totals"]
    kpis = {k: _num(v) for k, v in page.eval_on_selector_all(".kpi-value", FIELDS)}
    assert kpis == {"totals.sessions": t["sessions"], "totals.devices": t["install_days"],
                    "totals.gpus": t["gpus"], "totals.on_target_pct": t["on_target_pct"],
                    "totals.held_tier_pct": t["held_tier_pct"],
                    "totals.slow_session_pct": t["slow_session_pct"]}
    assert kpis["totals.sessions"] != doc["totals"]["sessions"] and t["gpus"] == len(RELEASE_PLAYED)
    rows = {r["profile"]: r["cells"] for r in _rows(page)}
    assert set(rows) == {g["profile"] for g in rel["gpus"]}
    for g in rel["gpus"]:
        c = rows[g["profile"]]
        assert c["tier"] == (g["tier"] or "—") and _num(c["sessions"]) == g["sessions"]
        assert _num(c["devices"]) == g["install_days"] and _num(c["on_target_pct"]) == g["on_target_pct"]
    every = {g["profile"]: g["sessions"] for g in doc["gpus"]}
    assert {p for p, c in rows.items() if _num(c["sessions"])} == {p for p, _ in RELEASE_PLAYED}
    assert any(_num(c["sessions"]) != every[p] for p, c in rows.items())


def test_gpu_page_is_the_json(site: tuple[Server, dict], open_page: Callable[..., Any], tmp_path: Path) -> None:
    srv, doc = site
    page = open_page()
    page.goto(f"{srv.url}/dashboard")
    page.locator(f'#fleet a[href="/dashboard/gpus/{OVERRIDDEN}"]').focus()
    with page.expect_navigation():
        page.keyboard.press("Enter")
    for profile in (OVERRIDDEN, "adreno-540"):
        if profile != OVERRIDDEN:
            page.goto(f"{srv.url}/dashboard/gpus/{profile}")
        g = next(x for x in doc["gpus"] if x["profile"] == profile)
        facts = dict(page.eval_on_selector_all(".facts dd", FIELDS))
        assert facts["tier"] == g["tier"]
        for k, key in (("target_fps", "target_fps"), ("settings_version", "settings_version"),
                       ("sessions", "sessions"), ("devices", "install_days"),
                       ("on_target_pct", "on_target_pct")):
            assert _num(facts[k]) == g[key], k
        for k in ("mean", "median", "p10"):
            assert _num(facts[f"fps.{k}"]) == g["fps"][k]
        for k in ("mean", "p90"):
            assert _num(facts[f"battery_drain_pct_per_h.{k}"]) == g["battery_drain_pct_per_h"][k]
        assert facts["override"].startswith("yes") == (profile == OVERRIDDEN)
        history = page.eval_on_selector_all("#changes tbody tr", """rows => rows.map(r => Object.fromEntries(
            [...r.querySelectorAll('[data-field]')].map(c => [c.dataset.field, c.textContent.trim()])))""")
        assert history == [{"version": str(c["version"]), "from_tier": c["from_tier"] or "—",
                            "to_tier": c["to_tier"], "target_fps": str(c["target_fps"]), "reason": c["reason"]}
                           for c in g["changes"]]
        # histograms per tier, the days (issue 14) and the rollouts (issue 15) are all in the JSON now
        assert page.locator(".nodata-block").count() == 0
        assert page.locator("svg").count() >= 1
        _shot(page, tmp_path / f"gpu-{profile}.png")
    assert any(c["reason"].startswith("override: thermal") for c in
               next(x for x in doc["gpus"] if x["profile"] == OVERRIDDEN)["changes"])


def _close(text: str, want: float | None) -> bool:
    """A page's statistic (four significant digits) against the JSON's value."""
    got = _num(text) if text not in ("", "—") and "none" not in text else None
    if want is None or got is None:
        return got is None and want is None
    return got == pytest.approx(want, rel=1e-3, abs=1e-12)


def test_gpu_page_days_histograms_and_rollouts_are_the_json(site: tuple[Server, dict],
                                                            open_page: Callable[..., Any],
                                                            tmp_path: Path) -> None:
    srv, doc = site
    page = open_page()
    g = next(x for x in doc["gpus"] if x["profile"] == ROLLOUT_GPU)
    page.goto(f"{srv.url}/dashboard/gpus/{ROLLOUT_GPU}")
    # per day: the JSON's trend, row by row (its FPS is the day's mean, and the header says so)
    days = page.eval_on_selector_all("#daily tbody tr", """rows => rows.map(r => [r.dataset.day,
        Object.fromEntries([...r.querySelectorAll('[data-field]')]
                           .map(c => [c.dataset.field, c.textContent.trim()]))])""")
    assert [d for d, _ in days] == [str(t["day"]) for t in g["trend"]] and days
    for (_, cells), t in zip(days, g["trend"], strict=True):
        assert _num(cells["sessions"]) == t["sessions"] and _num(cells["installs"]) == t["installs"]
        assert _num(cells["on_target_pct"]) == t["on_target_pct"] and _num(cells["fps_mean"]) == t["fps_mean"]
        assert _num(cells["drain_mean"]) == t["drain_mean"]
    assert "FPS mean" in page.locator("#daily thead").text_content()
    # a histogram per tier played: every bar's share of frames is the JSON's bucket over its total
    played = {t["tier"]: t["frame_time_histogram"] for t in g["tiers"] if sum(t["frame_time_histogram"])}
    figures = page.eval_on_selector_all("svg.histogram", """svgs => svgs.map(s => ({
        label: s.getAttribute('aria-label'),
        bars: [...s.querySelectorAll('rect title')].map(t => t.textContent),
        ticks: [...s.querySelectorAll('text.chart-label')].map(t => t.textContent),
        target: s.querySelectorAll('line.chart-target').length}))""")
    assert sorted(f["label"].split("tier ")[1].split(":")[0] for f in figures) == sorted(played)
    for f in figures:
        counts = played[f["label"].split("tier ")[1].split(":")[0]]
        shares = [float(b.split(": ")[1].split("%")[0]) for b in f["bars"]]
        assert shares == pytest.approx([100.0 * c / sum(counts) for c in counts], abs=0.051)
        assert {"8.3", "16.7", "33.3", "100", "target 33.3 ms"} <= set(f["ticks"]) and f["target"] == 1
        assert len(f["ticks"]) < 12  # a few key frame times, not a label per bucket
    # the rollouts with every decision's statistics
    [ro] = g["rollouts"]
    assert ro["status"] == "reverted"
    row = dict(page.eval_on_selector_all(f'#rollouts tr[data-rollout="{ro["id"]}"] [data-field]', FIELDS))
    assert row["state"] == "reverted" and row["to_tier"] == "ultra"
    assert _num(row["share_pct"]) == 100 * ro["share"]
    table = page.locator(f"#rollout-{ro['id']}")
    decided = ro["decisions"]
    groups = table.locator("tbody")
    assert groups.count() == len(decided)
    for i, d in enumerate(decided):
        body = groups.nth(i)
        assert body.locator('[data-field="action"]').text_content() == d["action"]
        assert body.locator('[data-field="reason"]').text_content() == d["reason"]
        metrics = (d["statistics"] or {}).get("metrics") or []
        cells = body.locator("tr[data-metric]").evaluate_all("""rows => rows.map(r => Object.fromEntries(
            [...r.querySelectorAll('[data-field]')].map(c => [c.dataset.field, c.textContent.trim()])))""")
        assert [c["name"] for c in cells] == [m["name"] for m in metrics]
        for c, m in zip(cells, metrics, strict=True):
            for k in ("control", "canary", "effect", "ci_low", "ci_high", "z_harm", "boundary_harm", "p_harm",
                      "z_promote", "boundary_promote", "p_promote"):
                assert _close(c[k], m[k]), (d["action"], m["name"], k, c[k], m[k])
            assert c["verdict"] == m["verdict"]
    assert [d["action"] for d in decided] == ["start", "revert"]
    verdicts = table.locator('tr[data-metric="on_target_share"] [data-field="verdict"]').all_text_contents()
    assert "worse" in verdicts
    _shot(page, tmp_path / f"gpu-{ROLLOUT_GPU}.png")


def test_gpu_page_keeps_the_window_and_release(site: tuple[Server, dict],
                                               open_page: Callable[..., Any]) -> None:
    """The GPU page reads the dashboard of its own window (and release) for its GPU only, as the
    fleet's link to it carries them."""
    srv, doc = site
    page = open_page()
    page.goto(f"{srv.url}/dashboard?window=7&reports=all")  # tegra-k1 has none in 7 days: shown when asked
    with page.expect_navigation():
        page.locator('#fleet a[href="/dashboard/gpus/tegra-k1?window=7"]').click()
    facts = dict(page.eval_on_selector_all(".facts dd", FIELDS))
    since = (datetime.now(UTC) - timedelta(days=7)).isoformat()
    week = HTTP.get(f"{srv.url}/v1/dashboard", params={"since": since, "profile": "tegra-k1"}, timeout=30,
                     headers={"Authorization": f"Bearer {DASH_TOKEN}"}).json()["gpus"][0]
    every = next(x for x in doc["gpus"] if x["profile"] == "tegra-k1")
    assert _num(facts["sessions"]) == week["sessions"] == 0 < every["sessions"]  # aged 10 days
    assert "last 7 days" in page.locator("#scope").text_content()
    assert page.locator(".crumbs a").get_attribute("href") == "/dashboard?window=7"
    page.goto(f"{srv.url}/dashboard/gpus/tegra-k1")
    assert _num(dict(page.eval_on_selector_all(".facts dd", FIELDS))["sessions"]) == every["sessions"]
    bad = HTTP.get(f"{srv.url}/dashboard/gpus/tegra-k1", params={"window": "bogus"}, timeout=30,
                    headers={"Authorization": f"Bearer {DASH_TOKEN}"})
    assert bad.status_code == 400 and "window must be one of" in bad.text


def test_tiers_page_is_the_json(site: tuple[Server, dict], open_page: Callable[..., Any],
                                tmp_path: Path) -> None:
    srv, doc = site
    page = open_page()
    page.goto(f"{srv.url}/dashboard/tiers")
    rows = page.eval_on_selector_all("#tiers tbody tr", """rows => rows.map(r => [r.dataset.tier,
        Object.fromEntries([...r.querySelectorAll('[data-field]')]
                           .map(c => [c.dataset.field, c.textContent.trim()]))])""")
    assert [t for t, _ in rows] == ["very-low", "low", "medium", "high", "ultra"]  # the ladder, lowest first
    by_tier = {t["tier"]: t for t in doc["tiers"]}
    for tier, c in rows:
        t = by_tier.get(tier)
        assert _num(c["gpus_served"]) == sum(1 for g in doc["gpus"] if g["tier"] == tier)
        assert _num(c["sessions"]) == (t["sessions"] if t else 0)
        assert _num(c["devices"]) == (t["install_days"] if t else 0)
        assert _num(c["on_target_pct"]) == (t["on_target_pct"] if t else None)
        assert _num(c["fps.median"]) == (t["fps"]["median"] if t else None)
    assert sum(_num(c["sessions"]) or 0 for _, c in rows) == doc["totals"]["sessions"]
    assert page.locator("svg.scatter circle").count() == 5
    _shot(page, tmp_path / "tiers.png")


AUDIT = (Path(__file__).parent / "web_audit.js").read_text()



def test_accessibility_basics(site: tuple[Server, dict], open_page: Callable[..., Any], browser: Any) -> None:
    srv, doc = site
    page = open_page()
    profile = next(g["profile"] for g in doc["gpus"] if len(g["changes"]) > 1)
    for path in ("/dashboard", f"/dashboard/gpus/{profile}", "/dashboard/tiers"):
        page.goto(f"{srv.url}{path}")
        result = page.evaluate(AUDIT)
        assert result["checked"] > 20, path  # the audit saw the page's text
        assert result["problems"] == [], (path, result["problems"])
    login = browser.new_page()  # logged out: the form
    try:
        login.goto(f"{srv.url}/dashboard/gpus/{profile}")
        assert urlparse(login.url).path == "/dashboard/login"
        result = login.evaluate(AUDIT)
        assert result["problems"] == [], result["problems"]
        login.get_by_label("Dashboard token").fill("wrong")
        login.keyboard.press("Enter")
        assert "not the dashboard token" in login.locator("[role=alert]").text_content()
        login.get_by_label("Dashboard token").fill(DASH_TOKEN)
        login.keyboard.press("Enter")
        login.wait_for_url(f"{srv.url}/dashboard/gpus/{profile}")  # back where it was going
    finally:
        login.close()


def test_the_fleet_opens_on_what_needs_attention(site: tuple[Server, dict], open_page: Callable[..., Any],
                                                tmp_path: Path) -> None:
    """A lead's page: the GPUs under target first (worst first), above the table; the GPUs
    without reports in the window hidden until asked, by one click."""
    srv, doc = site
    page = open_page()
    page.goto(f"{srv.url}/dashboard")
    under = sorted((g for g in doc["gpus"] if g["sessions"] and g["on_target_pct"] is not None
                    and g["on_target_pct"] < 90.0), key=lambda g: (g["on_target_pct"], g["profile"]))
    assert under and "adreno-540" in [g["profile"] for g in under]  # seeded too high: it misses
    listed = page.eval_on_selector_all("#attention-table tbody tr", "rows => rows.map(r => r.dataset.profile)")
    assert listed[:len(under)] == [g["profile"] for g in under]
    first = page.locator("#attention-table tbody tr").first
    assert _num(first.locator('[data-field="on_target_pct"]').text_content()) == under[0]["on_target_pct"]
    attention_y = page.locator("#attention").bounding_box()["y"]
    assert attention_y < page.locator("#fleet").bounding_box()["y"]  # it opens on them
    assert page.locator("#running-rollouts, #running-none").count() == 1
    # the table, by default, lists the GPUs with reports, the worst on target first
    reported = [g for g in doc["gpus"] if g["sessions"]]
    assert _visible(page) == _expected_order(doc, lambda g: g["on_target_pct"], False, _reported)
    assert _visible(page)[0] == under[0]["profile"]
    silent = [g["profile"] for g in doc["gpus"] if not g["sessions"]]
    assert silent and len(_rows(page)) == len(doc["gpus"])
    hidden = {r["profile"] for r in _rows(page) if r["hidden"]}
    assert hidden == set(silent)
    assert f"{len(silent)} GPUs without reports" in page.locator("#no-reports").text_content()
    _shot(page, tmp_path / "fleet-attention.png")
    with page.expect_navigation():
        page.get_by_role("link", name="Show the GPUs without reports").click()
    assert sorted(_visible(page)) == sorted(g["profile"] for g in doc["gpus"])
    assert len(reported) < len(doc["gpus"])


def test_a_reverted_canary_is_history_only(site: tuple[Server, dict], open_page: Callable[..., Any]) -> None:
    srv, doc = site
    g = next(x for x in doc["gpus"] if x["profile"] == ROLLOUT_GPU)
    (ro,) = g["rollouts"]
    assert ro["status"] == "reverted" and all(e["canary"] is None for e in g["served"])
    page = open_page()
    page.goto(f"{srv.url}/dashboard")
    # not running, not a change of the last day, not the row's change badge
    assert page.locator(f'#running-rollouts li[data-rollout="{ro["id"]}"]').count() == 0
    recent = page.locator("#recent-changes li").all_text_contents()
    assert not any(f"rollout {ro['id']}" in t for t in recent), recent
    titles = page.eval_on_selector_all(f'#fleet tr[data-profile="{ROLLOUT_GPU}"] .badge-changed',
                                       "bs => bs.map(b => b.title)")
    assert not any("rollout" in t for t in titles), titles
    served = page.locator(f'#fleet tr[data-profile="{ROLLOUT_GPU}"] [data-field="served"]').text_content()
    assert "canary" not in served
    page.goto(f"{srv.url}/dashboard/gpus/{ROLLOUT_GPU}")
    assert page.locator('#served [data-field="canary"]').all_text_contents() == ["none"] * len(g["served"])
    assert page.locator("#served [data-field=tier]").first.text_content() == g["served"][0]["tier"]
    marked = page.eval_on_selector_all("#changes tbody tr", "rows => rows.map(r => r.dataset.rollout || '')")
    assert [str(c["rollout"] or "") for c in g["changes"]] == marked and str(ro["id"]) in marked
    sentence = page.locator(f'#rollout-sentences li[data-rollout="{ro["id"]}"]').text_content()
    assert f"canary of `{ro['canary']['tier']}` on " in sentence and ": reverted after " in sentence
    assert "on the canary" in sentence or "% of canary installs" in sentence
    # the statistics are one click away, collapsed
    details = page.locator("#rollout-statistics")
    assert details.get_attribute("open") is None and not page.locator(f"#rollout-{ro['id']}").is_visible()
    details.locator("summary").click()
    assert page.locator(f"#rollout-{ro['id']}").is_visible()


def test_the_slow_session_rate_is_shown_for_a_gpu_whose_sessions_are_slow(
        site: tuple[Server, dict], open_page: Callable[..., Any]) -> None:
    srv, doc = site
    g = next(x for x in doc["gpus"] if x["profile"] == SLOW_GPU)
    assert g["vitals_sessions"] == len(SLOW_SHARES) and g["sessions"] == len(SLOW_SHARES) + 1
    assert g["slow_session_pct"] == 75.0  # 3 of the 4 judged sessions
    assert doc["totals"]["slow_session_pct"] == 75.0  # the only GPU whose reports carry a first minute
    page = open_page()
    page.goto(f"{srv.url}/dashboard")
    row = page.locator(f'#fleet tr[data-profile="{SLOW_GPU}"]')
    assert _num(row.locator('[data-field="slow_session_pct"]').text_content()) == 75.0
    kpi = page.locator('.kpi-value[data-field="totals.slow_session_pct"]').text_content()
    assert _num(kpi) == 75.0
    page.goto(f"{srv.url}/dashboard/gpus/{SLOW_GPU}")
    dd = page.locator('.facts dd[data-field="slow_session_pct"]').text_content()
    assert dd.startswith("75.00") and f"of {len(SLOW_SHARES)} sessions judged" in dd
    others = next(x for x in doc["gpus"] if x["profile"] == "adreno-530")
    assert others["slow_session_pct"] is None  # no report of it carried a first minute: no figure


def test_auth_over_http(site: tuple[Server, dict]) -> None:
    srv, doc = site
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        r = c.get("/dashboard/tiers")
        assert r.status_code == 303 and r.headers["location"] == "/dashboard/login?next=/dashboard/tiers"
        assert c.get("/dashboard", headers={"Authorization": "Bearer nope"}).status_code == 403
        # the pages take the JSON's tokens: the dashboard token and the admin token
        assert c.get("/dashboard", headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}).status_code == 200
        assert c.get("/v1/dashboard").status_code == 401  # no token, no cookie yet
        assert c.get("/dashboard", headers={"Authorization": "Basic eDp5"}).status_code == 401
        ok = c.get("/dashboard", headers={"Authorization": f"Bearer {DASH_TOKEN}"})
        assert ok.status_code == 200 and "default-src 'none'" in ok.headers["content-security-policy"]
        assert ok.headers["cache-control"] == "no-store"
        r = c.post("/dashboard/login", data={"token": DASH_TOKEN, "next": "https://evil.example/"})
        assert r.status_code == 303 and r.headers["location"] == "/dashboard"
        cookie = r.headers["set-cookie"]
        assert DASH_TOKEN not in cookie
        for attr in ("HttpOnly", "SameSite=strict", "Path=/dashboard", "Path=/v1/dashboard", "Max-Age=43200"):
            assert attr.lower() in cookie.lower(), attr
        assert c.get("/dashboard").status_code == 200  # the client kept the cookie
        # ... and the nav's JSON link works with it: the same reader, the same document
        js = c.get("/v1/dashboard")
        assert js.status_code == 200 and js.json()["totals"] == doc["totals"]
        assert c.get("/v1/admin/rollouts").status_code == 401  # the cookie reads, it does not administer
        value = c.cookies.get("fidelity_dashboard", path="/dashboard")
        c.cookies.clear()
        # the signature's last hex digit, always changed ("...00" was the real signature
        # once in 256 runs)
        forged = value[:-1] + ("0" if value[-1] != "0" else "1")
        c.cookies.set("fidelity_dashboard", forged, path="/dashboard")
        c.cookies.set("fidelity_dashboard", forged, path="/v1/dashboard")
        assert c.get("/dashboard").status_code == 303  # a forged cookie: the login form again
        assert c.get("/v1/dashboard").status_code == 401
        c.cookies.clear()
        admin_login = c.post("/dashboard/login", data={"token": ADMIN_TOKEN})  # either token logs in
        assert admin_login.status_code == 303 and c.get("/v1/dashboard").status_code == 200
        c.cookies.clear()
        assert c.post("/dashboard/login", data={"token": "wrong"}).status_code == 401
        assert c.post("/dashboard/login", json={"token": DASH_TOKEN}).status_code == 415
        bearer = {"Authorization": f"Bearer {DASH_TOKEN}"}
        # a release the service does not know would show all zeros: refused, naming the known ones
        for path in ("/dashboard", "/dashboard/gpus/adreno-530"):
            unknown = c.get(path, params={"app_version": "1.0"}, headers=bearer)
            assert unknown.status_code == 400, path
            assert f"app_version must be one of {RELEASE}, not &#39;1.0&#39;" in unknown.text, path
        gpu_rel = c.get("/dashboard/gpus/tegra-k1", params={"app_version": RELEASE}, headers=bearer)
        assert gpu_rel.status_code == 200 and f"release {RELEASE}" in gpu_rel.text
        # tegra-k1 has no report of that release: the page says so, not "no data yet"
        assert f"No reports in the last 30 days for release {RELEASE}." in gpu_rel.text
        assert "does not carry frame-time histograms" not in gpu_rel.text
        assert f"reports of the last 30 days, release {RELEASE}." in c.get(
            "/dashboard", params={"app_version": RELEASE}, headers=bearer).text
        # the report window reaches dashboard.build: the same totals as the JSON of that window
        recent = c.get("/v1/dashboard", params={"days": 7}, headers=bearer).json()["totals"]
        assert recent["sessions"] == doc["totals"]["sessions"] - dict((p, n) for p, n, _ in PLAYED)["tegra-k1"]
        week = c.get("/dashboard?window=7", headers=bearer).text
        assert f'data-field="totals.sessions">{recent["sessions"]:,}<' in week
        assert f'data-field="totals.on_target_pct">{recent["on_target_pct"]:.2f}<' in week
        assert "reports of the last 7 days, every release." in week
        bad = c.get("/dashboard?window=bogus", headers=bearer)
        assert bad.status_code == 400 and "window must be one of 1, 7, 14, 30, 90" in bad.text
        missing = c.get("/dashboard/gpus/no-such-gpu", headers=bearer)
        assert missing.status_code == 404 and "no GPU &#39;no-such-gpu&#39;" in missing.text
        js = c.get("/dashboard/static/dashboard.js")
        assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
        again = c.get("/dashboard/static/dashboard.js", headers={"If-None-Match": js.headers["etag"]})
        assert again.status_code == 304
        assert c.get("/dashboard/static/..%2Fpages.py").status_code == 404
        assert not [p for p in c.get("/openapi.json").json()["paths"] if p.startswith("/dashboard")]  # not API


def test_screenshot_command(site: tuple[Server, dict], tmp_path: Path) -> None:
    srv, doc = site
    out = tmp_path / "shots"
    run = subprocess.run([FIDELITY, "dashboard", "screenshot", "--database-url", srv.database_url,
                          "--out", str(out), "--json"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    busiest = max(doc["gpus"], key=lambda g: (len(g["changes"]), g["sessions"], g["profile"]))["profile"]
    report = json.loads(run.stdout)
    assert report == {"gpu": busiest, "screenshots": {
        k: str(out / f"dashboard-{n}.png") for k, n in (("fleet", "fleet"), ("gpu", f"gpu-{busiest}"),
                                                         ("tiers", "tiers"))}}
    for path in report["screenshots"].values():
        assert Path(path).read_bytes()[:4] == b"\x89PNG"
    bad = subprocess.run([FIDELITY, "dashboard", "screenshot", "--database-url", f"sqlite:///{tmp_path}/none.db"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "fidelity demo" in bad.stderr
    empty = tmp_path / "empty.db"
    empty.touch()
    broken = tmp_path / "broken.db"  # migrated, then a table lost: the service answers 500
    upgrade(f"sqlite:///{broken}")
    with sqlite3.connect(broken) as conn:
        conn.execute("DROP TABLE rollup_daily")
    for url, words in ((f"sqlite:///{empty}", "not a migrated fidelity database"),
                       ("postgresql+psycopg://nobody@127.0.0.1:1/none", "cannot read the database"),
                       (f"sqlite:///{broken}", "the service answered 500")):
        run = subprocess.run([FIDELITY, "dashboard", "screenshot", "--database-url", url, "--out", str(out)],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 2, (url, run.stderr)
        last = run.stderr.strip().splitlines()[-1]
        assert last.startswith("fidelity dashboard: error: --database-url") and words in last, run.stderr
        if url != f"sqlite:///{broken}":  # checked before the server starts (whose log has the 500's trace)
            assert len(run.stderr.strip().splitlines()) == 1 and "Traceback" not in run.stderr, run.stderr
