"""Rollups: maintained at ingest, they agree with `fidelity analytics rebuild` from the raw rows;
the fixed frame-time layout, its percentiles and slow frames; the dashboard's day filters."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import create_engine, text

from contracts.frame_histogram import FRAME_TIME_EDGES_MS, rebin, slow_frames
from contracts.on_target import ON_TARGET_SLACK, frame_on_target, session_on_target, slow_frame_ms
from service.bins import FPS_EDGES, quantile

from .servers import (
    DASH,
    FIDELITY,
    HTTP,
    KEY,
    Server,
    base_env,
    histogram_for,
    served,
    session_report,
    set_settings,
)

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

DERIVED = ("rollup_daily", "install_evidence", "version_evidence")


# -- the layout and the one definition of "on target" ------------------------------------------

def test_on_target_is_one_rule_for_frames_and_sessions() -> None:
    assert ON_TARGET_SLACK == 1.02
    assert slow_frame_ms(30) == pytest.approx(34.0) and slow_frame_ms(60) == pytest.approx(17.0)
    assert frame_on_target(33.9, 30) and not frame_on_target(34.1, 30)
    # a session passes when its mean frame time does: 1000 / 29.45 = 33.96 ms, 1000 / 29.35 = 34.07
    assert session_on_target(29.45, 30) and not session_on_target(29.35, 30)
    from simulator import engine_numpy, engine_tick

    # the simulator's per-frame rule is this one, in the compiled tick and in the reference engine
    assert engine_tick.ON_TARGET_SLACK is ON_TARGET_SLACK and engine_numpy.ON_TARGET_SLACK is ON_TARGET_SLACK


def test_the_layout_has_an_edge_at_every_on_target_boundary() -> None:
    for fps in (30, 60, 120):
        assert any(abs(e - slow_frame_ms(fps)) < 1e-9 for e in FRAME_TIME_EDGES_MS), fps
    counts = [0] * len(FRAME_TIME_EDGES_MS)
    counts[FRAME_TIME_EDGES_MS.index(33.0)] = 90  # 33-34 ms: on target at 30
    counts[FRAME_TIME_EDGES_MS.index(34.0)] = 10  # 34-36 ms: slow at 30
    assert slow_frames(counts, 30) == 10 and slow_frames(counts, 60) == 100


def test_rebinning_accepts_refinements_only() -> None:
    fine = [0.0, 16.0, 16.25, 16.5, 17.0]  # [0, 16) and [17, inf) span edges of ours, but are empty
    out = rebin(fine, [0, 2, 3, 4, 0])
    assert out[FRAME_TIME_EDGES_MS.index(16.0)] == 5 and out[FRAME_TIME_EDGES_MS.index(16.5)] == 4
    assert sum(out) == 9
    with pytest.raises(ValueError, match="spans the service's edge at 17"):
        rebin([0.0, 16.67, 33.33], [0, 5, 5])
    assert sum(rebin([0.0, 16.67, 33.33], [0, 0, 0])) == 0  # empty buckets say nothing: accepted


def test_quantiles_interpolate_inside_a_bin() -> None:
    counts = [0] * len(FPS_EDGES)
    counts[FPS_EDGES.index(28.0)] = 2  # 28-30
    counts[FPS_EDGES.index(30.0)] = 2  # 30-32
    assert quantile(FPS_EDGES, counts, 0.5) == pytest.approx(30.0)
    assert quantile(FPS_EDGES, counts, 0.25) == pytest.approx(29.0)
    assert quantile(FPS_EDGES, [0] * len(FPS_EDGES), 0.5) is None


def test_trend_points_follow_the_scalar_rules_row_by_row() -> None:
    # the trend is computed for every GPU x day row at once; each point must be what `_pct` and
    # `_r` give for its own row, a zero denominator (no sessions, no drain-counted session, no
    # frames) None rather than inf or nan
    import numpy as np

    from service.dashboard import TREND, _days, _pct, _r

    assert TREND == ("sessions", "installs", "on_target", "fps_sum", "drain_sum", "drain_n", "frames",
                     "slow_frames", "held_tier", "held_known", "slow_sessions", "vitals_sessions")
    rows = np.array([[3, 2, 2, 89.996, 61.0, 3, 5400, 7, 2, 3, 1, 3],
                     [1, 1, 1, 30.0, 0.0, 0, 1800, 0, 1, 1, 0, 0],   # no drain figure, none judged slow
                     [0, 0, 0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0],      # an empty day
                     [7, 4, 1, 200.123, 10.0, 6, 9000, 9000, 0, 0, 5, 6]], dtype=np.float64)  # held unknown
    days = [datetime(2026, 1, d + 1, tzinfo=UTC).date() for d in range(len(rows))]
    for p, d, (n, inst, on, fps, drain, dn, frames, slow, held, hn, ss, judged) in zip(
            _days(days, rows), days, rows, strict=True):
        assert (p.day, p.sessions, p.installs) == (d, int(n), int(inst))
        assert p.on_target_pct == _pct(on, n)
        assert p.fps_mean == (_r(fps / n) if n else None)
        assert p.drain_mean == (_r(drain / dn) if dn else None)
        assert p.slow_frame_pct == _pct(slow, frames)
        assert p.held_tier_pct == _pct(held, hn) and p.slow_session_pct == _pct(ss, judged)
    assert _days([], np.zeros((0, len(TREND)))) == []
    assert [p.drain_mean for p in _days(days, rows)] == [20.33, None, None, 1.67]


# -- rollups at ingest == rebuilt from raw rows -------------------------------------------------

def _snapshot(url: str) -> dict[str, list[tuple]]:
    engine = create_engine(url)
    out = {}
    with engine.connect() as c:
        for t in DERIVED:
            # prev_day is bookkeeping of ingest (the day an install played before), not a sum
            rows = c.execute(text(f"SELECT * FROM {t}")).mappings().all()
            rows = [tuple(v for k, v in r.items() if k != "prev_day") for r in rows]
            out[t] = sorted(tuple(round(v, 6) if isinstance(v, float) else v for v in r) for r in rows)
    engine.dispose()
    return out


def _rebuild(url: str) -> None:
    r = subprocess.run([FIDELITY, "analytics", "rebuild", "--database-url", url, "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def ingest_at(url: str, reports: list[dict], at: datetime) -> int:
    """Reports received at `at` (a past day), through the ingest code path in this process."""
    from service import rollups, store
    from service.config import ServiceSettings
    from service.deps import ServiceState
    from service.ingest import check
    from service.schemas import SessionReportIn

    state = ServiceState.build(ServiceSettings(database_url=url))
    try:
        state.cache.refresh()
        rows = check([SessionReportIn.model_validate(r) for r in reports], state.resolve_gpu,
                     state.display_hz, state.cache.served, state.ladder, state.cfg, at)
        with state.engine.begin() as c:
            store.ensure_partitions(c, at.date(), at.date())
        with state.factory() as s, s.begin():
            stored, _ = store.insert(s, rows)
            rollups.record(s, stored, state.ladder, state.cfg)
    finally:
        state.engine.dispose()
    return len(stored)


def _varied(server: Server) -> list[dict]:
    """Reports of several GPUs, versions, tiers, releases, installs, lengths and outcomes."""
    set_settings(server.database_url, "adreno-530", "high", 30)
    set_settings(server.database_url, "adreno-640", "ultra", 60, app_version="2.0")
    a530, a640 = served(server.url, "Adreno (TM) 530"), served(server.url, "Adreno (TM) 640", "2.0")
    out = []
    for i in range(24):
        sv, rel = (a530, ["", "1.0"][i % 2]) if i % 3 else (a640, "2.0")
        duration = [30.0, 600.0, 1200.0][i % 3]
        fps = round(sv["target_fps"] * (0.7 + 0.05 * (i % 7)), 2)
        out.append(session_report(
            f"v-{i}", sv, install_id=f"inst-{i % 5}", avg_fps=fps,
            duration_s=duration, battery_end_pct=90.0 - 6.0 * duration / 900.0,
            probe_fps=[None, 80.0, 20.0][i % 3], charging=i % 4 == 0, app_version=rel or None,
            final_tier=sv["tier"] if i % 5 else "low"))
    return out


def test_rollups_at_ingest_agree_with_a_rebuild(server: Server) -> None:
    reports = _varied(server)
    past = datetime.now(UTC) - timedelta(days=3)  # three days ago, then today (time runs forward)
    sv = served(server.url)
    assert ingest_at(server.database_url, [session_report(f"old-{i}", sv, install_id=f"inst-{i}")
                                           for i in range(3)], past) == 3
    for i in range(0, len(reports), 7):  # several batches: the rollups add up across them
        r = HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY, json={"sessions": reports[i:i + 7]})
        assert r.status_code == 200, r.text
    before = _snapshot(server.database_url)
    dash = HTTP.get(f"{server.url}/v1/dashboard", headers=DASH).json()
    assert dash["totals"]["sessions"] == len(reports) + 3
    assert before["version_evidence"] and before["install_evidence"] and before["rollup_daily"]
    _rebuild(server.database_url)
    after = _snapshot(server.database_url)
    for t in DERIVED:
        assert after[t] == before[t], t
    assert HTTP.get(f"{server.url}/v1/dashboard", headers=DASH).json() == dash
    # the day filters: the last day only, or from the past day on
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"days": 1}, headers=DASH).json()
    assert d["totals"]["sessions"] == len(reports)
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"days": 4}, headers=DASH).json()
    assert d["totals"]["sessions"] == len(reports) + 3 and len(d["days"]) == 2
    g = next(x for x in d["gpus"] if x["profile"] == "adreno-530")
    assert [p["day"] for p in g["trend"]] == [past.date().isoformat(), datetime.now(UTC).date().isoformat()]


@pytest.fixture(scope="module")
def raw_only(database_url: str) -> Iterator[Server]:
    srv = Server(database_url, base_env(FIDELITY_ROLLUPS_AT_INGEST="false"))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def test_rollups_off_at_ingest_then_rebuilt(raw_only: Server) -> None:
    from .servers import reset_database

    reset_database(raw_only.database_url)
    sv = served(raw_only.url)
    reports = [session_report(f"r-{i}", sv, install_id=f"i-{i % 4}", avg_fps=sv["target_fps"] - i % 3)
               for i in range(12)]
    assert HTTP.post(f"{raw_only.url}/v1/analytics/sessions", headers=KEY,
                      json={"sessions": reports}).json()["accepted"] == 12
    assert HTTP.get(f"{raw_only.url}/v1/dashboard", headers=DASH).json()["totals"]["sessions"] == 0
    _rebuild(raw_only.database_url)
    d = HTTP.get(f"{raw_only.url}/v1/dashboard", headers=DASH).json()
    assert d["totals"]["sessions"] == 12 and d["totals"]["install_days"] == 4
    g = next(x for x in d["gpus"] if x["profile"] == sv["profile"])
    frames = sum(sum(histogram_for(float(r["avg_fps"]), 900.0)["counts"]) for r in reports)
    assert sum(g["frame_time_histogram"]) == frames


def test_the_dashboard_reads_a_bounded_window(server: Server) -> None:
    """Rollups are kept for ever: with no window asked for, the dashboard reads the last 30 days
    (it read every day kept: 2.5 s and 4.9 MB for a year), and at most 90 are served."""
    sv = served(server.url)
    old = datetime.now(UTC) - timedelta(days=45)
    assert ingest_at(server.database_url, [session_report(f"w-{i}", sv, install_id=f"w-{i}")
                                           for i in range(3)], old) == 3
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json=session_report("w-new", sv, install_id="w-new")).status_code == 200
    d = HTTP.get(f"{server.url}/v1/dashboard", headers=DASH).json()
    today = datetime.now(UTC).date()
    assert d["since"] == (today - timedelta(days=29)).isoformat() and d["totals"]["sessions"] == 1
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"days": 90}, headers=DASH).json()
    assert d["totals"]["sessions"] == 4 and len(d["days"]) == 2
    assert HTTP.get(f"{server.url}/v1/dashboard", params={"days": 91}, headers=DASH).status_code == 422
    r = HTTP.get(f"{server.url}/v1/dashboard", headers=DASH,
                  params={"since": (datetime.now(UTC) - timedelta(days=120)).isoformat()})
    assert r.status_code == 422 and "at most 90 days" in r.json()["detail"]
    # a long since= with a short days= is the short window
    r = HTTP.get(f"{server.url}/v1/dashboard", headers=DASH,
                  params={"since": (datetime.now(UTC) - timedelta(days=120)).isoformat(), "days": 7})
    assert r.status_code == 200 and r.json()["totals"]["sessions"] == 1
