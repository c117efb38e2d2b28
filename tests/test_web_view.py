"""The dashboard pages' adapter and token check, without a browser: fields the dashboard JSON
does not carry yet render when present (so the JSON can grow without touching the pages), and
the login cookie cannot be forged or outlive its token. The pages against the real server, in
a real browser, are in test_web_pages.py."""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta

import pytest

from service.config import ServiceSettings
from service.web import pages, svg, view
from service.web.auth import PageAuth, page_token, reader_tokens, safe_next


def _gpu(profile: str, tier: str | None, on: float | None, sessions: int, **extra: object) -> dict:
    g = {
        "profile": profile, "tier": tier, "target_fps": 30, "settings_version": 1,
        "changes": [{"version": 1, "from_tier": None, "to_tier": tier or "low", "target_fps": 30,
                     "reason": "seed: x", "at": "2025-03-01T08:00:00+00:00"}],
        "sessions": sessions, "devices": sessions // 2,
        "fps": {"mean": 29.5, "median": 29.8, "p10": 27.1}, "on_target_pct": on,
        "battery_drain_pct_per_h": {"mean": 20.25, "p90": 31.5},
    }
    g.update(extra)
    return g


def _doc(**top: object) -> dict:
    gpus = [
        _gpu("adreno-540", "high", 91.5, 40),
        _gpu("mali-g71mp8", "medium", None, 0),
        _gpu("apple-a13", "ultra", 99.0, 12),
        _gpu("adreno-330", "high", 91.5, 8),
    ]
    return {"since": None, "totals": {"sessions": 60, "devices": 30, "gpus": 3, "on_target_pct": 93.33},
            "gpus": gpus, "tiers": [], **top}


TIERS = view.tier_table(["low", "medium", "high", "ultra"], [0.9, 0.94, 0.97, 1.0], [0.2, 0.4, 0.6, 1.0],
                        [0.6, 0.7, 0.85, 1.0], "test table", "test cost")


def test_sort_puts_missing_last_both_ways_and_breaks_ties_by_profile() -> None:
    rows = view.fleet(_doc(), TIERS, view.Filters()).rows
    asc = [r.profile for r in view.sort_rows(rows, "on_target_pct", desc=False)]
    desc = [r.profile for r in view.sort_rows(rows, "on_target_pct", desc=True)]
    assert asc == ["adreno-330", "adreno-540", "apple-a13", "mali-g71mp8"]
    assert desc == ["apple-a13", "adreno-330", "adreno-540", "mali-g71mp8"]
    by_vendor = [r.vendor for r in view.sort_rows(rows, "vendor", desc=True)]
    assert by_vendor == ["Qualcomm", "Qualcomm", "Arm", "Apple"]


def test_filters_hide_rows_and_refuse_bad_values() -> None:
    v = view.fleet(_doc(), TIERS, view.Filters.from_query({"vendor": "Qualcomm", "tier": "high"}))
    assert v.hidden == {"mali-g71mp8", "apple-a13"}
    assert v.tiers == ["medium", "high", "ultra"]  # the ladder's order, only tiers served
    assert v.app_versions is None
    for bad, word in (({"window": "3"}, "window"), ({"sort": "drop table"}, "sort"), ({"dir": "up"}, "dir"),
                      ({"vendor": "x" * 65}, "vendor")):
        with pytest.raises(ValueError, match=word):
            view.Filters.from_query(bad)
    now = datetime(2025, 3, 10, tzinfo=UTC)
    assert view.Filters(window="7").since(now) == now - timedelta(days=7)
    assert view.Filters().since(now) == now - timedelta(days=30) and view.Filters().days == 30  # the default


def test_override_read_from_the_history_until_the_document_carries_it() -> None:
    def with_reasons(*reasons: str) -> dict:
        g = _gpu("adreno-540", "low", 50.0, 10)
        g["changes"] += [{"version": i + 2, "from_tier": "high", "to_tier": "low", "target_fps": 30,
                          "reason": r, "at": "2025-03-02T08:00:00+00:00"} for i, r in enumerate(reasons)]
        return g

    assert view.gpu_row(with_reasons("override: too hot")).override
    assert not view.gpu_row(with_reasons("override: too hot", "override removed")).override
    assert not view.gpu_row(with_reasons("step down: 60% of 20 sessions missed")).override
    assert not view.gpu_row({**with_reasons("override: too hot"), "override": False}).override
    row = view.gpu_row(with_reasons("override: too hot"))
    assert [b.kind for b in row.badges] == ["override", "changed"]
    assert row.badges[1].text == "high → low"


def test_a_release_with_its_own_settings_is_shown_beside_the_default() -> None:
    """Policy steps are per release: a row showing only the every-release tier would hide what
    the release being played is served."""
    rel = [{"profile": "adreno-302", "app_version": "*", "tier": "medium", "target_fps": 30,
            "settings_version": 2, "source": "seed"},
           {"profile": "adreno-302", "app_version": "1.3.0", "tier": "very-low", "target_fps": 30,
            "settings_version": 4, "source": "policy"}]
    row = view.gpu_row(_gpu("adreno-302", "medium", 0.0, 16, releases=rel))
    assert [(b.kind, b.text) for b in row.badges] == [("release", "1.3.0: very-low")]
    assert "settings v4" in row.badges[0].title
    same = [rel[0], {**rel[1], "tier": "medium"}]
    assert view.gpu_row(_gpu("adreno-302", "medium", 0.0, 16, releases=same)).badges == ()


def test_fields_the_json_will_gain_are_rendered_when_present() -> None:
    today = datetime(2025, 3, 14).date()
    daily = [{"day": (today - timedelta(days=d)).isoformat(), "sessions": 10 + d, "on_target_pct": 90.0 - d,
              "fps_median": 29.0 + d / 10, "drain_mean": 20.0 + d} for d in (0, 1, 2, 5)]
    hist = {"high": {"edges_ms": [0.0, 16.7, 33.3, 50.0], "counts": [5, 80, 10, 5]},
            "medium": {"edges_ms": [0.0, 16.7, 33.3], "counts": [10, 85, 5]}}
    rollout = {"id": "r7", "state": "active", "to_tier": "ultra", "share_pct": 10, "evidence": "probe 78 FPS"}
    doc = _doc(app_versions=["1.2.0", "1.3.0"])
    doc["gpus"][0].update(daily=daily, frame_time_histograms=hist, rollouts=[rollout], slow_frame_pct=2.5,
                          frame_time_ms={"p50": 33.1, "p90": 35.2, "p99": 48.9})

    v = view.fleet(doc, TIERS, view.Filters())
    row = next(r for r in v.rows if r.profile == "adreno-540")
    assert row.frame_p90_ms == 35.2
    assert row.trend is not None and len(row.trend) == view.TREND_DAYS
    assert row.trend[-1] == 90.0 and row.trend[-3] == 88.0 and row.trend[-4] is None and row.trend[-6] == 85.0
    assert any(b.kind == "rollout" and "ultra 10%" in b.text for b in row.badges)
    html = pages.render("fleet.html", v=v, columns=view.FLEET_COLUMNS, windows=list(view.WINDOWS),
                        sort_url=lambda k: f"?sort={k}", title="t", missing_p90=False, missing_trend=False)
    assert html.count('class="chart sparkline"') == 1  # only the GPU that has days
    assert re.search(r'<select id="f-app" name="app_version">', html)  # enabled: versions exist
    assert '<option value="1.3.0">1.3.0</option>' in html

    g = view.gpu(doc, "adreno-540")
    assert g is not None and g.histograms is not None and g.daily is not None and g.rollouts
    assert g.histograms["high"].count("<rect") == 4 and g.histograms["medium"].count("<rect") == 3
    assert g.daily.days[0] < g.daily.days[-1]  # oldest first
    html = pages.gpu_html(g)
    assert "No data yet" not in html
    assert "probe 78 FPS" in html and html.count("<polyline") >= 2

    bare = view.gpu(_doc(), "adreno-540")
    assert bare is not None and bare.histograms is None and bare.daily is None and bare.rollouts is None
    assert pages.gpu_html(bare).count("No data yet") == 3
    assert view.gpu(_doc(), "no-such-gpu") is None


def test_login_cookie_is_signed_expires_and_dies_with_the_token() -> None:
    auth = PageAuth("s3cret-token")
    value = auth.cookie_value("s3cret-token", now=1000.0)
    assert "s3cret" not in value
    assert auth.cookie_ok(value, now=1001.0)
    assert not auth.cookie_ok(value, now=1000.0 + 13 * 3600)  # expired
    who, epoch, exp, sig = value.split(".")
    assert not auth.cookie_ok(f"{who}.{epoch}.{int(exp) + 86400}.{sig}", now=1001.0)  # extended by hand
    assert not auth.cookie_ok(f"{who}.{int(epoch) + 1}.{exp}.{sig}", now=1001.0)  # another epoch
    assert not auth.cookie_ok(f"{exp}.{sig}", now=1001.0)  # the format before epochs
    assert not auth.cookie_ok(value[:-1] + ("0" if value[-1] != "0" else "1"), now=1001.0)
    assert not PageAuth("rotated-token").cookie_ok(value, now=1001.0)
    assert not PageAuth("").token_ok("")
    assert safe_next("/dashboard/gpus/x?y=1") == "/dashboard/gpus/x?y=1"
    for evil in ("https://evil.example/", "//evil.example", "/v1/admin", None, "/dashboard\\@evil"):
        assert safe_next(evil) == "/dashboard"


def test_page_token_prefers_the_dashboard_token(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FIDELITY_DASHBOARD_TOKEN", raising=False)
    assert page_token(ServiceSettings(admin_token="adm")) == "adm"
    assert page_token(ServiceSettings(admin_token="")) == ""
    monkeypatch.setenv("FIDELITY_DASHBOARD_TOKEN", "dash")
    assert page_token(ServiceSettings(admin_token="adm")) == "dash"


def test_the_histogram_labels_the_frame_budgets_and_marks_the_target() -> None:
    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

    counts = [0] * BUCKETS
    counts[FRAME_TIME_EDGES_MS.index(33.0)] = 90
    counts[FRAME_TIME_EDGES_MS.index(50.0)] = 10
    chart = str(svg.histogram(FRAME_TIME_EDGES_MS, counts, "h", target_ms=1000 / 30))
    labels = re.findall(r'<text class="chart-label"[^>]*>([^<]*)</text>', chart)
    assert {"8.3", "16.7", "33.3", "100", "target 33.3 ms"} <= set(labels)
    assert len(labels) < 12  # a few key times, not one per bucket (36 overlapping labels)
    line = re.search(r'<line class="chart-target" x1="([\d.]+)"', chart)
    bar = re.search(r'<rect class="chart-bar" x="([\d.]+)"[^>]*><title>33-34 ms', chart)
    assert line and bar and float(bar.group(1)) - 2 <= float(line.group(1)) <= float(bar.group(1)) + 12
    assert chart.count("<rect") == BUCKETS
    assert "chart-target" not in str(svg.histogram(FRAME_TIME_EDGES_MS, counts, "h"))


def test_install_days_and_the_days_fps_are_labelled_for_what_they_are() -> None:
    trend = [{"day": "2025-03-13", "sessions": 10, "installs": 7, "on_target_pct": 90.0, "fps_mean": 29.1,
              "drain_mean": 20.0}]
    doc = _doc()
    doc["gpus"][0].update(trend=trend)
    g = view.gpu(doc, "adreno-540")
    assert g is not None and g.daily is not None and g.daily.fps_stat == "mean" and g.daily.installs == [7]
    html = pages.gpu_html(g)
    assert "FPS mean" in html and "FPS median</th>" not in html and "Median FPS" not in html
    assert "Install-days" in html and "not distinct installs" in html
    assert dict((c.key, c.header) for c in view.FLEET_COLUMNS)["devices"] == "Install-days"


def test_a_rollouts_decisions_are_rendered_with_their_statistics() -> None:
    metric = {"name": "on_target_share", "role": "primary", "test": "two-proportion z (installs)",
              "control": 1.0, "canary": 0.0, "effect": -1.0, "ci_low": -1.145, "ci_high": -0.8555,
              "tolerance": 0.0,
              "z_harm": 6.63, "boundary_harm": 2.04, "p_harm": 1.64e-11, "z_promote": -10.6,
              "boundary_promote": 1.73, "p_promote": 1.0, "verdict": "worse"}
    ro = {"id": 4, "profile": "adreno-540", "status": "reverted", "share": 0.1, "canary": {"tier": "ultra"},
          "reason": "test", "latest": {"reason": "revert at look 1"}, "decisions": [
              {"at": "2025-03-01T08:00:00+00:00", "by": "admin", "action": "start", "share_from": 0.0,
               "share_to": 0.1, "reason": "high -> ultra", "statistics": None},
              {"at": "2025-03-02T08:00:00+00:00", "by": "policy", "action": "revert", "share_from": 0.1,
               "share_to": 0.0, "reason": "revert at look 1: on_target_share ...",
               "statistics": {"look": {"index": 1, "info_fraction": 0.5, "final": False, "installs_control": 31,
                                       "installs_canary": 13}, "metrics": [metric],
                              "missing": ["drain_pct_per_h"]}}]}
    doc = _doc()
    doc["gpus"][0]["rollouts"] = [ro]
    g = view.gpu(doc, "adreno-540")
    assert g is not None and g.rollouts is not None
    [r] = g.rollouts
    assert [d.action for d in r.decisions] == ["start", "revert"] and r.decisions[0].metrics == []
    m = r.decisions[1].metrics[0]
    assert (m.effect, m.ci_low, m.z_harm, m.boundary_harm, m.p_harm, m.p_promote) == (
        -1.0, -1.145, 6.63, 2.04, 1.64e-11, 1.0)
    assert r.decisions[1].look == "look 1 (information 0.50, 31/13 installs)"
    html = pages.gpu_html(g)
    assert 'id="rollout-4"' in html and 'data-metric="on_target_share"' in html
    for field, text in (("p_harm", "1.64e-11"), ("boundary_harm", "2.04"), ("ci_high", "-0.8555"),
                        ("verdict", "worse"), ("missing", "drain_pct_per_h: no evidence")):
        assert re.search(rf'data-field="{field}">{re.escape(text)}<', html), field


def test_the_gpu_page_link_keeps_the_window_and_release() -> None:
    assert view.Filters().query() == ""
    f = view.Filters.from_query({"window": "7", "app_version": "1.3.0", "vendor": "Arm", "sort": "sessions"})
    assert f.query() == "?window=7&app_version=1.3.0"  # the fleet's own filters stay on the fleet
    doc = _doc()
    html = pages.render("fleet.html", v=view.fleet(doc, TIERS, f), columns=view.FLEET_COLUMNS,
                        windows=list(view.WINDOWS), sort_url=lambda k: "?", title="t", missing_p90=True,
                        missing_trend=True)
    assert 'href="/dashboard/gpus/adreno-540?window=7&amp;app_version=1.3.0"' in html


def test_the_pages_take_both_reader_tokens() -> None:
    auth = PageAuth(reader_tokens(ServiceSettings(admin_token="adm", dashboard_token="dash")))
    assert auth.token_ok("adm") and auth.token_ok("dash") and not auth.token_ok("other")
    value = auth.cookie_value("dash", now=1000.0)
    assert auth.cookie_ok(value, now=1001.0)
    assert auth.cookie_principal(value, now=1001.0) != auth.cookie_principal(
        auth.cookie_value("adm", now=1000.0), now=1001.0)  # each token's holders revoke apart
    # rotating either token logs everyone out
    assert not PageAuth(("dash", "adm2")).cookie_ok(value, now=1001.0)
    assert not PageAuth(("dash2", "adm")).cookie_ok(value, now=1001.0)
    assert reader_tokens(ServiceSettings(admin_token="", dashboard_token="")) == ()


def test_the_tier_column_sorts_by_the_ladder_not_the_alphabet() -> None:
    doc = _doc()
    doc["gpus"].append(_gpu("adreno-306", "low", 50.0, 4))
    doc["gpus"].append(_gpu("adreno-305", "custom", 50.0, 4))  # not on the ladder: after it
    doc["gpus"].append(_gpu("adreno-304", None, None, 0))
    f = view.Filters.from_query({"sort": "tier"})
    v = view.fleet(doc, TIERS, f)
    assert [r.tier for r in v.rows] == ["low", "medium", "high", "high", "ultra", "custom", None]
    desc = view.fleet(doc, TIERS, view.Filters.from_query({"sort": "tier", "dir": "desc"})).rows
    assert [r.tier for r in desc] == ["custom", "ultra", "high", "high", "medium", "low", None]
    html = pages.render("fleet.html", v=v, columns=view.FLEET_COLUMNS, windows=list(view.WINDOWS),
                        sort_url=lambda k: "?", title="t", missing_p90=True, missing_trend=True)
    keys = re.findall(r'data-field="tier" data-sort="([^"]*)"', html)
    # the script sorts the cells' text (a GPU without a tier has none: last): its order is the server's
    assert keys[:-1] == sorted(keys[:-1]) and keys[0] == "000:low" and keys[-2:] == ["004:custom", ""]


def test_a_gpu_without_reports_in_the_window_says_so() -> None:
    """The service's document carries histograms and days (empty for a GPU without reports): the
    page says there were no reports, not that the dashboard lacks the figures."""
    doc = _doc(frame_time_edges_ms=[0.0, 16.7, 33.3])
    for g in doc["gpus"]:
        g.update(tiers=[], trend=[])
    g = view.gpu(doc, "mali-g71mp8")
    assert g is not None and g.histograms is None and g.daily is None and not g.missing
    html = pages.gpu_html(g, view.Filters(window="7", app_version="1.3.0"))
    assert "No data yet" not in html.replace("No data yet: the dashboard does not carry rollouts", "")
    assert html.count("No reports in the last 7 days for release 1.3.0.") == 2
    assert "every release" not in html and "release 1.3.0" in html
    busy = view.gpu(doc, "adreno-540")  # reports without histograms: not "no reports"
    assert busy is not None and "No frame-time histograms in these reports." in pages.gpu_html(busy)
    assert view.gpu(_doc(), "mali-g71mp8").missing == {"histograms", "daily"}  # type: ignore[union-attr]


def test_the_release_filter_lists_registered_releases_and_the_scope_names_it() -> None:
    doc = _doc()
    f = view.Filters.from_query({"app_version": "1.3.0"})
    v = view.fleet(doc, TIERS, f, ["1.3.0"])
    assert v.app_versions == ["1.3.0"]
    html = pages.render("fleet.html", v=v, columns=view.FLEET_COLUMNS, windows=list(view.WINDOWS),
                        sort_url=lambda k: "?", title="t", missing_p90=True, missing_trend=True)
    assert '<option value="1.3.0" selected>1.3.0</option>' in html
    assert re.search(r'id="scope">[^<]*reports of the last 30 days, release 1\.3\.0\.', html)
    assert view.Filters.from_query({"app_version": "all"}).app_version == ""  # an old link: every release


# -- a lead's page: attention first, rollouts in a sentence, the tier each release gets ----------------------

def _reverted(profile: str = "adreno-302") -> dict:
    """A 20 % canary of `high` reverted after a day (the service's RolloutOut as JSON)."""
    metric = {"name": "held_tier_share", "role": "primary", "control": 0.96, "canary": 0.0,
              "verdict": "worse"}
    return {"id": 7, "profile": profile, "app_version": "1.4.2", "direction": "up", "status": "reverted",
            "share": 0.0, "control": {"tier": "low", "target_fps": 30, "settings_version": 3},
            "canary": {"tier": "high", "target_fps": 30, "settings_version": 4}, "plan": {}, "source": "admin",
            "reason": "try", "started_at": "2025-03-08T08:00:00+00:00", "ended_at": "2025-03-09T08:00:00+00:00",
            "latest": None, "decisions": [
                {"at": "2025-03-08T08:00:00+00:00", "by": "admin", "action": "start", "share_from": 0.0,
                 "share_to": 0.2, "reason": "try", "statistics": None},
                {"at": "2025-03-09T08:00:00+00:00", "by": "policy", "action": "revert", "share_from": 0.2,
                 "share_to": 0.0, "reason": "revert at look 1: held_tier_share ...",
                 "statistics": {"metrics": [metric]}}]}


def test_a_rollout_is_one_plain_sentence() -> None:
    assert view.rollout_sentence(_reverted(), "Adreno 302") == (
        "canary of `high` on Adreno 302 (release 1.4.2), 20 % of installs: reverted after 1 day: "
        "0 % of canary installs held the tier served against 96 % of control")
    running = {**_reverted(), "status": "running", "share": 0.5, "ended_at": None, "decisions": []}
    now = datetime(2025, 3, 8, 11, tzinfo=UTC)
    assert view.rollout_sentence(running, "Adreno 302", now).startswith(
        "canary of `high` on Adreno 302 (release 1.4.2), 50 % of installs: running for 3 hours: no look yet")


def test_the_fleet_opens_on_what_needs_attention_and_a_reverted_canary_is_history() -> None:
    now = datetime(2025, 3, 9, 12, tzinfo=UTC)
    doc = _doc()
    doc["gpus"][0]["battery_drain_pct_per_h"] = {"mean": 41.0, "p90": 50.0}  # adreno-540: over the limit
    doc["gpus"].append(_gpu("adreno-302", "low", 40.0, 20, rollouts=[_reverted()]))
    start = {"version": 4, "from_tier": "low", "to_tier": "high", "target_fps": 30, "rollout": 7,
             "reason": "rollout 7: canary at 20 % of installs: try", "at": "2025-03-09T08:00:00+00:00"}
    revert = {**start, "from_tier": "high", "to_tier": "low", "reason": "rollout 7 reverted: " + "x" * 300}
    step = {"version": 5, "from_tier": "low", "to_tier": "very-low", "target_fps": 30, "rollout": None,
            "reason": "step down: " + "why " * 60, "at": "2025-03-09T09:00:00+00:00"}
    doc["gpus"][-1]["changes"] += [start, revert]
    doc["gpus"][2]["changes"].append(step)  # apple-a13 changed for everyone
    v = view.fleet(doc, TIERS, view.Filters(), drain_limit=30.0, now=now)
    assert [a.row.profile for a in v.attention] == ["adreno-302", "adreno-540"]  # the worst first
    assert "on target" in v.attention[0].why[0] and "over the limit of 30" in v.attention[1].why[0]
    assert v.running == []  # reverted: not running
    # the changes of the last day: apple-a13's step, never the canary's start or revert
    assert [x.profile for x in v.recent] == ["apple-a13"]
    assert v.recent[0].title.endswith("why ") and len(v.recent[0].text) <= view.REASON_CHARS
    assert [b.kind for b in view.gpu_row(doc["gpus"][-1]).badges] == []  # no change badge for a canary
    assert v.no_reports == {"mali-g71mp8"} and "mali-g71mp8" in v.hidden
    assert "mali-g71mp8" not in view.fleet(doc, TIERS, view.Filters(reports="all"), now=now).hidden
    html = pages.render("fleet.html", v=v, columns=view.FLEET_COLUMNS, windows=list(view.WINDOWS),
                        sort_url=lambda k: "?", title="t", missing_p90=True, missing_trend=True)
    assert html.index('id="attention"') < html.index('id="fleet"')
    assert 'title="' + step["reason"].strip() in html or step["reason"].strip() in html  # whole, on hover
    assert "1 GPU without reports in this window is hidden" in html and "?reports=all" in html
    g = view.gpu(doc, "adreno-302")
    assert g is not None and g.rollouts is not None
    assert g.rollouts[0].sentence.endswith(
        "0 % of canary installs held the tier served against 96 % of control")
    assert [c.rollout for c in g.changes] == [None, 7, 7]


def test_each_release_is_shown_what_it_gets() -> None:
    canary = {"rollout": 9, "tier": "medium", "target_fps": 30, "settings_version": 5, "share": 0.2}
    served = [{"app_version": "1.4.2", "tier": "low", "target_fps": 30, "settings_version": 4,
               "source": "policy", "own": True, "override": False, "canary": canary},
              {"app_version": "*", "tier": "very-low", "target_fps": 30, "settings_version": 2,
               "source": "seed", "own": True, "override": False, "canary": None}]
    row = view.gpu_row(_gpu("adreno-308", "very-low", 80.0, 10, served=served))
    assert [x.label for x in row.others] == ["1.4.2"]
    assert row.others[0].text() == ("low at 30 FPS (v4); canary medium at 30 FPS to 20 % of installs "
                                    "(rollout 9)")
    g = view.gpu({"gpus": [_gpu("adreno-308", "very-low", 80.0, 10, served=served)]}, "adreno-308")
    assert g is not None
    html = pages.gpu_html(g)
    assert 'id="served"' in html and 'data-release="1.4.2"' in html and "every other release" in html


def test_the_gpu_page_shows_the_tier_rules_prediction_beside_what_is_served() -> None:
    pred = {"tier": "medium", "target_fps": 30, "holds_margin": True, "settled_fps": 58.04}
    g = view.gpu({"gpus": [_gpu("adreno-530", "low", 95.0, 10, predicted=pred)]}, "adreno-530")
    assert g is not None and g.row.predicted == "medium at 30 FPS (settled 58.0 FPS on it)"
    html = pages.gpu_html(g)
    assert re.search(r'data-field="predicted">medium at 30 FPS \(settled 58.0 FPS on it\)<', html)
    weak = view.gpu_row(_gpu("adreno-302", "very-low", 10.0, 4, predicted={
        "tier": "very-low", "target_fps": 30, "holds_margin": False, "settled_fps": 21.9}))
    assert weak.predicted == ("very-low at 30 FPS (settled 21.9 FPS on it, the lowest tier: none holds "
                              "1.3 x the target)")
    fallback = view.gpu_row(_gpu("generic-gles3-low", "very-low", None, 0, predicted={
        "tier": "very-low", "target_fps": 30, "holds_margin": False, "settled_fps": None}))
    assert fallback.predicted == "very-low at 30 FPS (the default for GPUs no profile knows)"
    bare = view.gpu({"gpus": [_gpu("adreno-530", "low", 95.0, 10)]}, "adreno-530")
    assert bare is not None and 'data-field="predicted"' not in pages.gpu_html(bare)
