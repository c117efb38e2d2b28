"""The pages' view model, from the dashboard document: the one adapter between the JSON of
`GET /v1/dashboard` (`service.dashboard.build`) and the templates.

Every number a page shows is read here from that document; nothing here queries the database
or aggregates reports. What the pages add is labels (a GPU's name and vendor from its profile,
each tier's measured quality and cost from the workload the renderer exported) and ordering.

Elements the document does not carry yet are read from the field named below when it is present
and shown as "no data yet" otherwise, so when the JSON gains a field only this module changes:
- per GPU `frame_time_ms: {p50, p90, p99}` and `slow_frame_pct` (frame-time percentiles),
- per GPU `daily: [{day, sessions, on_target_pct, fps_median, drain_mean}]` (the 14-day sparkline,
  FPS and drain per day; the service's `trend` carries the day's mean FPS, and the pages say so),
- per GPU `frame_time_histograms: {tier: {edges_ms, counts}}` (histogram per tier),
- per GPU `rollouts: [{id, state, to_tier, share_pct, evidence}]` or the service's `RolloutOut`
  (status, share, decisions with their statistics per metric) and `override`,
- top level `app_versions: [str]` (the app-version filter).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from functools import lru_cache
from typing import Any
from urllib.parse import urlencode

from markupsafe import Markup

from device_profiles import load_profiles
from service.schemas import HELD_TIER_DOC, ON_TARGET_DOC, SLOW_SESSION_DOC, DashboardOut
from service.web import svg

TREND_DAYS = 14
# the time-window filter, days: the dashboard serves at most 90 (`service.dashboard.MAX_DAYS`), and
# its own default, 30, is the pages' (no "all time": rollups are kept for ever)
WINDOWS = {"1": 1, "7": 7, "14": 14, "30": 30, "90": 90}
DEFAULT_WINDOW = "30"
DEFAULT_SORT = "on_target_pct"  # ascending: the GPUs that miss most come first
# what needs a lead's attention: a GPU with fewer of its sessions on target than this (percent), or
# whose mean drain is over the policy's limit (`policy_max_drain_pct_per_h`)
UNDER_TARGET_PCT = 90.0
RECENT_H = 24  # "the changes of the last day"
REASON_CHARS = 160  # a reason shown shortened (the full text on hover)


@dataclass(frozen=True)
class Column:
    key: str
    header: str
    title: str
    numeric: bool = True


FLEET_COLUMNS = (
    Column("profile", "GPU", "GPU profile", numeric=False),
    Column("vendor", "Vendor", "GPU vendor", numeric=False),
    Column("tier", "Tier", "tier served now", numeric=False),
    Column("target_fps", "Target FPS", "target frame rate served now"),
    Column("on_target_pct", "On target %", ON_TARGET_DOC),
    Column("held_tier_pct", "Held the tier served %", HELD_TIER_DOC),
    Column("slow_session_pct", "Slow sessions %", SLOW_SESSION_DOC),
    Column("frame_p90_ms", "Frame p90 ms", "90th percentile frame time"),
    Column("fps_median", "FPS median", "median of the sessions' average FPS"),
    Column("fps_p10", "FPS p10", "10th percentile of the sessions' average FPS"),
    Column("drain_mean", "Drain %/h", "mean battery drain, percent per hour (not charging)"),
    Column("sessions", "Sessions", "session reports"),
    Column("devices", "Install-days", "installs that reported, counted once a day for each (tier, settings "
           "version, release) they played: an install that played on 5 days counts 5. Not distinct installs "
           "(which would need a scan of every report)"),
)
INSTALL_DAYS_NOTE = ("Install-days: each day's installs summed over the days (and over the tiers, settings "
                     "versions and releases an install played that day), not distinct installs: an install "
                     "that played on 5 days counts 5.")
SORT_KEYS = {c.key for c in FLEET_COLUMNS}
# the named session metrics' descriptions, as the JSON documents them (one name, one meaning)
METRIC_DOCS = {"on_target": ON_TARGET_DOC, "held_tier": HELD_TIER_DOC, "slow_session": SLOW_SESSION_DOC}


@dataclass(frozen=True)
class Filters:
    window: str = DEFAULT_WINDOW
    vendor: str = ""
    tier: str = ""
    app_version: str = ""
    sort: str = DEFAULT_SORT
    desc: bool = False
    reports: str = ""  # "all": the GPUs without reports in the window too (hidden by default)

    @classmethod
    def from_query(cls, q: Mapping[str, str]) -> Filters:
        """From the page's query string; a bad value is a ValueError naming it (a 400)."""
        window = q.get("window", DEFAULT_WINDOW) or DEFAULT_WINDOW
        if window not in WINDOWS:
            raise ValueError(f"window must be one of {', '.join(WINDOWS)} (days), not {window!r}")
        sort = q.get("sort", DEFAULT_SORT) or DEFAULT_SORT
        if sort not in SORT_KEYS:
            raise ValueError(f"sort must be one of {', '.join(sorted(SORT_KEYS))}, not {sort!r}")
        order = q.get("dir", "asc") or "asc"
        if order not in ("asc", "desc"):
            raise ValueError("dir must be asc or desc")
        vals = {k: q.get(k, "") for k in ("vendor", "tier", "app_version")}
        for k, v in vals.items():
            if len(v) > 64:
                raise ValueError(f"{k} is at most 64 characters")
        if vals["app_version"] == "all":  # an old link's spelling of every release
            vals["app_version"] = ""
        reports = q.get("reports", "") or ""
        if reports not in ("", "all"):
            raise ValueError(f"reports must be all (every GPU) or absent (those with reports), not {reports!r}")
        return cls(window=window, sort=sort, desc=order == "desc", reports=reports, **vals)

    def query(self) -> str:
        """The report window and release as a query string ("" for neither): what a GPU's page and
        the way back to the fleet keep (vendor, tier and sort are the fleet's own)."""
        q = {k: v for k, v in (("window", self.window if self.window != DEFAULT_WINDOW else ""),
                               ("app_version", self.app_version)) if v and v != "all"}
        return f"?{urlencode(q)}" if q else ""

    @property
    def days(self) -> int:
        """The window as the dashboard takes it: the last N UTC days, today included."""
        return WINDOWS[self.window]

    def since(self, now: datetime | None = None) -> datetime:
        return (now or datetime.now(UTC)) - timedelta(days=self.days)


@dataclass(frozen=True)
class Badge:
    kind: str  # changed | override | release | rollout: the CSS class
    text: str
    title: str


@dataclass(frozen=True)
class Served:
    """What a player of one release gets now (the JSON's `served`)."""

    app_version: str
    tier: str | None
    target_fps: int | None
    settings_version: int | None
    source: str | None
    own: bool
    override: bool
    canary_rollout: int | None = None
    canary_tier: str | None = None
    canary_target_fps: int | None = None
    canary_share_pct: float | None = None

    @property
    def label(self) -> str:
        return "every other release" if self.app_version == "*" else self.app_version

    def text(self) -> str:
        """"low at 30 FPS (v4)", with the canary where one runs."""
        base = "the fallback (nothing stored)" if self.tier is None else (
            f"{self.tier} at {self.target_fps} FPS (v{self.settings_version})")
        if self.canary_tier is None:
            return base
        return (f"{base}; canary {self.canary_tier} at {self.canary_target_fps} FPS to "
                f"{self.canary_share_pct:g} % of installs (rollout {self.canary_rollout})")


def _served(g: Mapping[str, Any]) -> tuple[Served, ...]:
    out = []
    for x in g.get("served") or []:
        c = x.get("canary") or {}
        out.append(Served(str(x["app_version"]), x.get("tier"), x.get("target_fps"), x.get("settings_version"),
                          x.get("source"), bool(x.get("own")), bool(x.get("override")), c.get("rollout"),
                          c.get("tier"), c.get("target_fps"), _pct_of(c.get("share")) if c else None))
    return tuple(out)


@dataclass(frozen=True)
class GpuRow:
    profile: str
    name: str
    vendor: str
    tier: str | None
    target_fps: int | None
    settings_version: int | None
    sessions: int
    devices: int
    on_target_pct: float | None
    held_tier_pct: float | None
    slow_session_pct: float | None
    vitals_sessions: int
    fps_mean: float | None
    fps_median: float | None
    fps_p10: float | None
    drain_mean: float | None
    drain_p90: float | None
    frame_p50_ms: float | None
    frame_p90_ms: float | None
    frame_p99_ms: float | None
    slow_frame_pct: float | None
    trend: tuple[float | None, ...] | None  # on-target % per day, the last TREND_DAYS days
    override: bool
    badges: tuple[Badge, ...]
    served: tuple[Served, ...] = ()  # what a player of each release gets now
    predicted: str | None = None  # the tier rule's tier and target for the service's game

    @property
    def others(self) -> tuple[Served, ...]:
        """The releases served otherwise than the row's headline tier and target."""
        return tuple(x for x in self.served if (x.tier, x.target_fps) != (self.tier, self.target_fps)
                     or x.canary_tier is not None)

    def sparkline(self) -> Markup | None:
        if self.trend is None:
            return None
        return svg.sparkline(self.trend, f"{self.profile}: on-target % per day, last {TREND_DAYS} days")


@dataclass(frozen=True)
class FleetTotals:
    sessions: int
    devices: int
    gpus: int
    on_target_pct: float | None
    held_tier_pct: float | None = None
    slow_session_pct: float | None = None


@dataclass(frozen=True)
class Attention:
    """A GPU that needs a lead's attention, and why."""

    row: GpuRow
    why: tuple[str, ...]


@dataclass(frozen=True)
class Line:
    """One plain sentence of the fleet page's summary, about one GPU (its full text on hover)."""

    profile: str
    text: str
    title: str
    rollout: int | None = None


@dataclass(frozen=True)
class FleetView:
    totals: FleetTotals
    rows: list[GpuRow]  # every GPU, in the requested order
    hidden: frozenset[str]  # profiles the vendor and tier filters leave out (kept in the page, hidden)
    vendors: list[str]
    tiers: list[str]
    app_versions: list[str] | None  # None: the document has none yet
    filters: Filters
    tier_rank: dict[str, int] = field(default_factory=dict)  # the ladder, lowest first: the tier column's order
    attention: list[Attention] = field(default_factory=list)  # worst first
    running: list[Line] = field(default_factory=list)  # running rollouts, one sentence each
    recent: list[Line] = field(default_factory=list)  # changes of the settings in force, last RECENT_H hours
    no_reports: frozenset[str] = frozenset()  # GPUs without reports in the window (hidden until asked)
    drain_limit: float | None = None


@dataclass(frozen=True)
class Change:
    version: int
    from_tier: str | None
    to_tier: str
    target_fps: int
    reason: str
    at: str
    rollout: int | None = None  # a canary's history (start, ramp, revert, abort), not a change

    @property
    def short_reason(self) -> str:
        return _short(self.reason)


@dataclass(frozen=True)
class Daily:
    days: list[str]
    sessions: list[int | None]
    on_target_pct: list[float | None]
    fps_median: list[float | None]  # the day's FPS figure: the median where the document has one
    drain_mean: list[float | None]
    fps_stat: str = "median"  # which one: "median" or "mean" (the service's trend has the mean)
    installs: list[int | None] = field(default_factory=list)  # install-days of the day (see the note)


@dataclass(frozen=True)
class MetricRow:
    """One metric of a decision: the statistics the plan judged it by (`RolloutDecision.metrics`)."""

    name: str
    test: str
    control: float | None
    canary: float | None
    effect: float | None
    ci_low: float | None
    ci_high: float | None
    z_harm: float | None
    boundary_harm: float | None
    p_harm: float | None
    z_promote: float | None
    boundary_promote: float | None
    p_promote: float | None
    verdict: str


@dataclass(frozen=True)
class RolloutDecisionRow:
    at: str
    by: str
    action: str
    share_from_pct: float | None
    share_to_pct: float | None
    reason: str
    look: str  # "look 2 (information 0.50, 31/13 installs)", or "" without a look
    metrics: list[MetricRow]
    missing: list[str]  # guardrails without evidence at that look


@dataclass(frozen=True)
class Rollout:
    id: str
    state: str
    to_tier: str
    share_pct: float | None
    evidence: str
    decisions: list[RolloutDecisionRow] = field(default_factory=list)
    sentence: str = ""  # the rollout in one plain sentence (`rollout_sentence`)


@dataclass(frozen=True)
class GpuView:
    row: GpuRow
    changes: list[Change]
    histograms: dict[str, Markup] | None  # tier -> SVG; None: the document has none yet
    daily: Daily | None
    fps_chart: Markup | None
    drain_chart: Markup | None
    rollouts: list[Rollout] | None  # None: no rollouts in the document (issue 15)
    # of "histograms" and "daily", those the document does not carry at all (not merely empty:
    # a GPU without reports in the window has empty ones)
    missing: frozenset[str] = frozenset()


@dataclass(frozen=True)
class TierRow:
    name: str
    quality: float | None
    relative_cost: float | None
    render_scale: float | None
    gpus_served: int
    sessions: int
    devices: int
    on_target_pct: float | None
    fps_median: float | None
    drain_mean: float | None
    held_tier_pct: float | None = None
    slow_session_pct: float | None = None


@dataclass(frozen=True)
class TiersView:
    rows: list[TierRow]
    players_chart: Markup
    quality_cost_chart: Markup
    provenance: str
    cost_basis: str


@dataclass(frozen=True)
class TierLadderView:
    """The game's tiers as the renderer measured them (the workload file), lowest first."""

    names: tuple[str, ...]
    quality: dict[str, float]
    relative_cost: dict[str, float]
    render_scale: dict[str, float]
    provenance: str
    cost_basis: str


@lru_cache(maxsize=1)
def _profiles() -> dict[str, tuple[str, str]]:
    return {p.id: (p.name, p.vendor) for p in load_profiles()}


def _doc(doc: DashboardOut | Mapping[str, Any]) -> Mapping[str, Any]:
    # a mapping too, so fields the model does not declare yet reach the adapter (and its tests)
    return doc.model_dump(mode="json") if isinstance(doc, DashboardOut) else doc


def _get(d: Mapping[str, Any] | None, *path: str) -> Any:
    for k in path:
        if not isinstance(d, Mapping):
            return None
        d = d.get(k)
    return d


def _installs(x: Mapping[str, Any]) -> int:
    """Install-days: the service's `install_days` (each day's installs per rollup row, summed: an
    install counts once per day and per tier, settings version and release it played, so this is
    not distinct installs, and the pages say so), or a document's older `devices`."""
    return int(x.get("install_days", x.get("devices", 0)) or 0)


def _daily(g: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """Per-day points: the service's `trend` ({day, sessions, installs, on_target_pct, fps_mean,
    drain_mean, slow_frame_pct}) or a document's `daily`."""
    return list(g.get("daily") or g.get("trend") or [])


def _float(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) else None


def _pct_of(share: Any) -> float | None:
    return None if _float(share) is None else round(100.0 * float(share), 1)


def _decision(d: Mapping[str, Any]) -> RolloutDecisionRow:
    st = d.get("statistics") or {}
    look = st.get("look") or {}
    text = ""
    if look:
        text = (f"look {look.get('index')} (information {_float(look.get('info_fraction')) or 0:.2f}"
                f"{', final' if look.get('final') else ''}, {look.get('installs_control')}/"
                f"{look.get('installs_canary')} installs)")
    metrics = [MetricRow(str(m.get("name", "")), str(m.get("test", "")), *(_float(m.get(k)) for k in (
        "control", "canary", "effect", "ci_low", "ci_high", "z_harm", "boundary_harm", "p_harm", "z_promote",
        "boundary_promote", "p_promote")), str(m.get("verdict", ""))) for m in st.get("metrics") or []]
    return RolloutDecisionRow(
        _when(d["at"]) if d.get("at") else "", str(d.get("by", "")), str(d.get("action", "")),
        _pct_of(d.get("share_from")), _pct_of(d.get("share_to")), str(d.get("reason", "")), text, metrics,
        [str(x) for x in st.get("missing") or []])


def _rollouts(g: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The service's RolloutOut (status, share 0-1, canary arm, decisions) in the pages' terms."""
    out = []
    for r in g.get("rollouts") or []:
        if "status" not in r:  # already in the pages' terms
            out.append(r)
            continue
        decisions = r.get("decisions") or []
        latest = r.get("latest") or {}
        evidence = str(latest.get("reason") or (decisions[-1]["reason"] if decisions else r.get("reason", "")))
        out.append({"id": r.get("id"), "state": r["status"], "to_tier": _get(r, "canary", "tier"),
                    "share_pct": _pct_of(r.get("share")), "evidence": evidence,
                    "decisions": [_decision(d) for d in decisions]})
    return out


def _histograms(d: Mapping[str, Any], g: Mapping[str, Any]) -> dict[str, Mapping[str, Any]] | None:
    """Frame-time histogram per tier: a document's `frame_time_histograms`, or the service's per-tier
    stats (`tiers[].frame_time_histogram`) on the dashboard's `frame_time_edges_ms`."""
    if g.get("frame_time_histograms"):
        return g["frame_time_histograms"]  # type: ignore[no-any-return]
    edges = d.get("frame_time_edges_ms")
    if not edges:
        return None
    out = {t["tier"]: {"edges_ms": edges, "counts": t["frame_time_histogram"]}
           for t in g.get("tiers") or [] if sum(t.get("frame_time_histogram") or []) > 0}
    return out or None


def _today(d: Mapping[str, Any]) -> str | None:
    t = d.get("today") or d.get("until")
    return None if t is None else str(t)


def _app_versions(d: Mapping[str, Any]) -> list[str] | None:
    if "app_versions" in d:
        return d["app_versions"]  # type: ignore[no-any-return]
    if not any("releases" in g for g in d.get("gpus") or []):
        return None
    found = sorted({r["app_version"] for g in d["gpus"] for r in g.get("releases") or []
                    if r.get("app_version") not in (None, "", "*")})
    return found or None  # no release of its own yet: no app-version filter


def _override(g: Mapping[str, Any]) -> bool:
    if "override" in g:
        return bool(g["override"])
    # today's document has no override flag: the store records every pin and unpin in the history
    # with these reasons, so the latest such entry says whether one is in force
    for c in reversed(g.get("changes") or []):
        reason = str(c.get("reason", ""))
        if reason == "override removed":
            return False
        if reason.startswith("override: "):
            return True
    return False


def _trend(g: Mapping[str, Any], today: str | None) -> tuple[float | None, ...] | None:
    daily = _daily(g)
    if not daily:
        return None
    by_day = {d["day"]: d.get("on_target_pct") for d in daily}
    end = datetime.fromisoformat(today or max(by_day)).date()
    return tuple(by_day.get((end - timedelta(days=TREND_DAYS - 1 - i)).isoformat()) for i in range(TREND_DAYS))


def _badges(g: Mapping[str, Any], override: bool) -> tuple[Badge, ...]:
    out = []
    changes = g.get("changes") or []
    if override:
        last = changes[-1] if changes else {}
        out.append(Badge("override", "override", str(last.get("reason", "pinned by an admin"))))
    changes = [c for c in changes if c.get("rollout") is None]  # a canary's history is not a change
    if len(changes) > 1:  # changed since the first seeding
        c = changes[-1]
        out.append(Badge("changed", f"{c.get('from_tier') or '-'} → {c['to_tier']}",
                         f"v{c['version']} at {_when(c['at'])}: {c['reason']}"))
    # a release with settings of its own: without an app-version filter the row shows the
    # every-release settings, which a release's own (policy steps are per release) replace
    for rel in g.get("releases") or []:
        if rel.get("app_version") not in (None, "*") and (rel.get("tier"), rel.get("target_fps")) != (
                g.get("tier"), g.get("target_fps")):
            out.append(Badge("release", f"{rel['app_version']}: {rel.get('tier') or 'unsupported'}",
                             f"release {rel['app_version']} is served {rel.get('tier')} at "
                             f"{rel.get('target_fps')} FPS (settings v{rel.get('settings_version')}, "
                             f"{rel.get('source')})"))
    for r in _rollouts(g):
        if r.get("state") in (None, "active", "running"):
            share = r.get("share_pct")
            out.append(Badge("rollout", f"rollout → {r.get('to_tier', '?')}"
                             + (f" {share:g}%" if isinstance(share, int | float) else ""),
                             str(r.get("evidence", ""))))
    return tuple(out)


def _when(at: str | datetime) -> str:
    t = at if isinstance(at, datetime) else datetime.fromisoformat(str(at))
    if t.tzinfo is not None:
        t = t.astimezone(UTC)
    return t.strftime("%Y-%m-%d %H:%M UTC")


def gpu_row(g: Mapping[str, Any], today: str | None = None) -> GpuRow:
    name, vendor = _profiles().get(g["profile"], (g["profile"], "unknown"))
    override = _override(g)
    return GpuRow(
        profile=g["profile"], name=name, vendor=vendor, tier=g.get("tier"),
        target_fps=g.get("target_fps"), settings_version=g.get("settings_version"),
        sessions=g["sessions"], devices=_installs(g), on_target_pct=g.get("on_target_pct"),
        held_tier_pct=g.get("held_tier_pct"), slow_session_pct=g.get("slow_session_pct"),
        vitals_sessions=int(g.get("vitals_sessions") or 0),
        fps_mean=_get(g, "fps", "mean"), fps_median=_get(g, "fps", "median"), fps_p10=_get(g, "fps", "p10"),
        drain_mean=_get(g, "battery_drain_pct_per_h", "mean"),
        drain_p90=_get(g, "battery_drain_pct_per_h", "p90"),
        frame_p50_ms=_get(g, "frame_time_ms", "p50"), frame_p90_ms=_get(g, "frame_time_ms", "p90"),
        frame_p99_ms=_get(g, "frame_time_ms", "p99"),
        slow_frame_pct=g.get("slow_frame_pct", _get(g, "frame_time_ms", "slow_frame_pct")),
        trend=_trend(g, today), override=override, badges=_badges(g, override), served=_served(g),
        predicted=_predicted(g.get("predicted")),
    )


def _predicted(p: Mapping[str, Any] | None) -> str | None:
    """The JSON's `predicted` (the tier rule's answer) in words."""
    if not p:
        return None
    why = (f"settled {p['settled_fps']:.1f} FPS on it" if p.get("settled_fps") is not None
           else "the default for GPUs no profile knows")
    held = "" if p.get("holds_margin", True) or p.get("settled_fps") is None else \
        ", the lowest tier: none holds 1.3 x the target"
    return f"{p['tier']} at {p['target_fps']} FPS ({why}{held})"


def sort_rows(rows: Sequence[GpuRow], key: str, desc: bool, ladder: Sequence[str] = ()) -> list[GpuRow]:
    """By `key` (text case-blind; tiers by their place in `ladder`, lowest first, tiers not on it
    after it by name), ties by profile id; rows without a value last either way."""
    rank = {n: i for i, n in enumerate(ladder)}

    def value(r: GpuRow) -> Any:
        v = getattr(r, key)
        if key == "tier":
            return (rank.get(v, len(rank)), v.lower())
        return v.lower() if isinstance(v, str) else v

    present = sorted((r for r in rows if getattr(r, key) is not None), key=lambda r: r.profile)
    present.sort(key=value, reverse=desc)  # stable: ties keep the profile order
    return present + sorted((r for r in rows if getattr(r, key) is None), key=lambda r: r.profile)


_METRIC_WORDS = {  # a rollout metric in the vocabulary of the pages (share metrics: of installs)
    "on_target_share": "on target", "held_tier_share": "held the tier served",
    "slow_frame_share": "slow frames", "slow_session_share": "slow sessions", "drain_pct_per_h": "drain (%/h)",
}


def _duration(seconds: float) -> str:
    """A plain duration: "1 day", "3 hours", "12 minutes"."""
    for unit, n in (("day", 86400), ("hour", 3600), ("minute", 60)):
        if seconds >= n:
            k = round(seconds / n)
            return f"{k} {unit}{'s' if k != 1 else ''}"
    return "under a minute"


def _aware(at: Any) -> datetime | None:
    if at is None:
        return None
    t = at if isinstance(at, datetime) else datetime.fromisoformat(str(at))
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _figure(m: Mapping[str, Any]) -> str:
    """A metric's two arms in a plain clause."""
    name, c, k = str(m.get("name", "")), _float(m.get("control")), _float(m.get("canary"))
    words = _METRIC_WORDS.get(name, name)
    if c is None or k is None:
        return f"{words}: no figure"
    if name in ("on_target_share", "held_tier_share"):
        return f"{100 * k:.0f} % of canary installs {words} against {100 * c:.0f} % of control"
    if name.endswith("_share"):
        return f"{words} {100 * k:.1f} % on the canary against {100 * c:.1f} % on control"
    return f"{words} {k:.1f} on the canary against {c:.1f} on control"


def rollout_sentence(r: Mapping[str, Any], name: str, now: datetime | None = None) -> str:
    """One rollout (the service's `RolloutOut` as JSON) in one plain sentence, e.g. "canary of
    `high` on Adreno 302, 20 % of installs: reverted after 1 day: 0 % of canary installs held the
    tier served against 96 % of control"."""
    decisions = r.get("decisions") or []
    status = str(r.get("status", ""))
    ending = next((d for d in reversed(decisions) if d.get("action") in ("revert", "abort")), None)
    if status == "running":
        share = _float(r.get("share"))
    elif status == "promoted":
        share = 1.0
    else:
        share = _float(ending.get("share_from")) if ending else _float(r.get("share"))
    rel = r.get("app_version")
    where = f"{name}" + (f" (release {rel})" if rel not in (None, "", "*") else "")
    head = (f"canary of `{_get(r, 'canary', 'tier')}` on {where}, "
            f"{100 * (share or 0.0):.0f} % of installs")
    start = _aware(r.get("started_at"))
    end = _aware(r.get("ended_at")) or now or datetime.now(UTC)
    took = _duration((end - start).total_seconds()) if start else ""
    state = f"running for {took}" if status == "running" else f"{status} after {took}"
    judged = next((d for d in reversed(decisions) if _get(d, "statistics", "metrics")), None)
    if judged is None:
        latest = r.get("latest") or {}
        return f"{head}: {state}: no look yet" + (
            f" ({latest.get('reason')!s})" if status == "running" and latest.get("reason") else "")
    metrics = judged["statistics"]["metrics"]
    worse = [m for m in metrics if str(m.get("verdict", "")).startswith("worse")]
    m = worse[0] if worse and judged.get("action") == "revert" else metrics[0]
    return f"{head}: {state}: {_figure(m)}"


def _short(text: str) -> str:
    return text if len(text) <= REASON_CHARS else text[: REASON_CHARS - 1].rstrip() + "…"


def _recent(d: Mapping[str, Any], names: Mapping[str, str], now: datetime) -> list[Line]:
    """Changes of the settings in force in the last `RECENT_H` hours (a first seeding changes
    nothing a player had; a canary's start, ramps, revert and abort are rollout history), newest first."""
    out = []
    since = now - timedelta(hours=RECENT_H)
    for g in d["gpus"]:
        for c in g.get("changes") or []:
            at = _aware(c.get("at"))
            if c.get("rollout") is not None or c.get("from_tier") is None or at is None or at < since:
                continue
            rel = c.get("app_version")
            text = (f"{names.get(g['profile'], g['profile'])}"
                    + (f" (release {rel})" if rel not in (None, "", "*") else "")
                    + f": {c['from_tier']} → {c['to_tier']} at {c['target_fps']} FPS, v{c['version']}, "
                    f"{_when(at)}: {c['reason']}")
            out.append((at, Line(g["profile"], _short(text), text)))
    return [x for _, x in sorted(out, key=lambda p: p[0], reverse=True)]


def fleet(doc: DashboardOut | Mapping[str, Any], tiers: TierLadderView, f: Filters,
          releases: Sequence[str] = (), drain_limit: float | None = None,
          now: datetime | None = None) -> FleetView:
    """The fleet page's model; `releases` adds the registered releases to the document's own;
    `drain_limit` (%/h, the policy's) marks the GPUs that drain over it."""
    d = _doc(doc)
    now = now or datetime.now(UTC)
    rows = [gpu_row(g, _today(d)) for g in d["gpus"]]
    no_reports = frozenset(r.profile for r in rows if not r.sessions)
    hidden = frozenset(r.profile for r in rows if (f.vendor and r.vendor != f.vendor)
                       or (f.tier and r.tier != f.tier) or (r.profile in no_reports and f.reports != "all"))
    t = d["totals"]
    seen_tiers = {r.tier for r in rows if r.tier}
    attention = []
    for r in rows:
        why = []
        if r.sessions and r.on_target_pct is not None and r.on_target_pct < UNDER_TARGET_PCT:
            why.append(f"{r.on_target_pct:g} % of sessions on target (under {UNDER_TARGET_PCT:g} %)")
        if drain_limit is not None and r.drain_mean is not None and r.drain_mean > drain_limit:
            why.append(f"drains {r.drain_mean:g} %/h, over the limit of {drain_limit:g} %/h")
        if why:
            attention.append(Attention(r, tuple(why)))
    attention.sort(key=lambda a: (a.row.on_target_pct if a.row.on_target_pct is not None else 101.0,
                                  -(a.row.drain_mean or 0.0), a.row.profile))
    names = {r.profile: r.name for r in rows}
    running = [Line(g["profile"], text := rollout_sentence(ro, names[g["profile"]], now), text, ro.get("id"))
               for g in d["gpus"] for ro in g.get("rollouts") or [] if ro.get("status") == "running"]
    return FleetView(
        totals=FleetTotals(t["sessions"], _installs(t), t["gpus"], t.get("on_target_pct"),
                           t.get("held_tier_pct"), t.get("slow_session_pct")),
        rows=sort_rows(rows, f.sort, f.desc, tiers.names), hidden=hidden,
        vendors=sorted({r.vendor for r in rows}),
        tiers=[n for n in tiers.names if n in seen_tiers] + sorted(seen_tiers - set(tiers.names)),
        app_versions=sorted(set(_app_versions(d) or ()) | set(releases)) or None, filters=f,
        tier_rank={n: i for i, n in enumerate(tiers.names)},
        attention=attention, running=running, recent=_recent(d, names, now), no_reports=no_reports,
        drain_limit=drain_limit,
    )


def gpu(doc: DashboardOut | Mapping[str, Any], profile: str) -> GpuView | None:
    d = _doc(doc)
    g = next((x for x in d["gpus"] if x["profile"] == profile), None)
    if g is None:
        return None
    row = gpu_row(g, _today(d))
    changes = [Change(c["version"], c.get("from_tier"), c["to_tier"], c["target_fps"], c["reason"],
                      _when(c["at"]), c.get("rollout")) for c in g.get("changes") or []]
    hists = _histograms(d, g)
    target_ms = 1000.0 / row.target_fps if row.target_fps else None
    histograms = None if not hists else {
        t: svg.histogram(h["edges_ms"], h["counts"],
                         f"{profile}, tier {t}: share of frames per frame-time bucket"
                         + (f", target {target_ms:.1f} ms" if target_ms else ""), target_ms=target_ms)
        for t, h in hists.items()}
    daily = None
    fps_chart = drain_chart = None
    if _daily(g):
        ds = sorted(_daily(g), key=lambda x: str(x["day"]))
        median = any("fps_median" in x for x in ds)  # the service's trend has the day's mean FPS
        daily = Daily([str(x["day"]) for x in ds], [x.get("sessions") for x in ds],
                      [x.get("on_target_pct") for x in ds],
                      [x.get("fps_median") if median else x.get("fps_mean") for x in ds],
                      [x.get("drain_mean") for x in ds], "median" if median else "mean",
                      [x.get("installs") for x in ds])
        fps_chart = svg.line_chart(daily.days, daily.fps_median, f"{profile}: {daily.fps_stat} FPS per day", "")
        drain_chart = svg.line_chart(daily.days, daily.drain_mean, f"{profile}: battery drain per day, %/h", "")
    rollouts = None
    if "rollouts" in g:
        sentences = [rollout_sentence(r, row.name) if "status" in r else str(r.get("evidence", ""))
                     for r in g.get("rollouts") or []]
        rollouts = [Rollout(str(r.get("id", "")), str(r.get("state", "")), str(r.get("to_tier", "")),
                            r.get("share_pct"), str(r.get("evidence", "")), list(r.get("decisions") or []),
                            text)
                    for r, text in zip(_rollouts(g), sentences, strict=True)]
    missing = frozenset(k for k, carried in (
        ("histograms", "frame_time_histograms" in g or "frame_time_edges_ms" in d),
        ("daily", "daily" in g or "trend" in g)) if not carried)
    return GpuView(row, changes, histograms, daily, fps_chart, drain_chart, rollouts, missing)


def tiers_view(doc: DashboardOut | Mapping[str, Any], table: TierLadderView) -> TiersView:
    d = _doc(doc)
    by_tier = {t["tier"]: t for t in d["tiers"]}
    served: dict[str, int] = {}
    for g in d["gpus"]:
        if g.get("tier"):
            served[g["tier"]] = served.get(g["tier"], 0) + 1
    names = list(table.names) + sorted((set(by_tier) | set(served)) - set(table.names))
    rows = []
    for n in names:
        t = by_tier.get(n, {})
        rows.append(TierRow(
            name=n, quality=table.quality.get(n), relative_cost=table.relative_cost.get(n),
            render_scale=table.render_scale.get(n), gpus_served=served.get(n, 0),
            sessions=t.get("sessions", 0), devices=_installs(t), on_target_pct=t.get("on_target_pct"),
            fps_median=_get(t, "fps", "median"), drain_mean=_get(t, "battery_drain_pct_per_h", "mean"),
            held_tier_pct=t.get("held_tier_pct"), slow_session_pct=t.get("slow_session_pct"),
        ))
    players = svg.bars([(r.name, float(r.devices)) for r in rows], "install-days per tier played")
    qc = svg.scatter([(r.relative_cost, r.quality, float(r.devices), r.name) for r in rows
                      if r.relative_cost is not None and r.quality is not None],
                     "quality (SSIM against ultra) against GPU cost relative to ultra; "
                     "marker area: install-days",
                     "GPU time relative to ultra", "quality (SSIM vs ultra)")
    return TiersView(rows, players, qc, table.provenance, table.cost_basis)


def tier_table(names: Sequence[str], quality: Sequence[float], cost: Sequence[float],
               scale: Sequence[float], provenance: str, cost_basis: str) -> TierLadderView:
    return TierLadderView(tuple(names), dict(zip(names, quality, strict=True)),
                          dict(zip(names, cost, strict=True)), dict(zip(names, scale, strict=True)),
                          provenance, cost_basis)
