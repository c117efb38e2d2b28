"""From stored reports to rollups and evidence: the one code path of ingest (`record`, in the same
transaction as the raw rows) and of `fidelity analytics rebuild` (`rebuild`, from the raw rows).

Per report, the dashboard's named session metrics (`contracts.session_metrics`), summed per GPU x
tier x release x settings version x day: *on target*, *held the tier served*, and Android vitals'
*slow session* (of the sessions judged: those that carried their first minute apart).

Per report, what the policy reads of it (its thresholds are the `policy_*` settings in force;
after changing them run `fidelity analytics rebuild`):
- *counted*: long enough to say anything (`policy_min_session_s`; a 5 s session does not);
- *missed*: counted, and its average FPS was not on target (`contracts.on_target`), or the client's
  governor left the served tier downwards, or its uncapped probe was under `policy_margin` x target;
- *long*: at least `policy_up_min_session_s` (shorter sessions end before the device is hot);
- *room*: long, on target, and the probe predicts at least `policy_margin` x `policy_up_slack` x
  target on the next tier (by that GPU's own tier cost table, `TierLadder.gpu_costs`); a report
  without a probe has room when its governor stepped up. The slack is the band between the step
  down (under the margin) and the step up (over margin x slack) that keeps a GPU on the edge still.

Per install (one vote per GPU x release x settings version, whatever its number of sessions): it
*missed* when more than half of its counted sessions missed (its median session), it had *room*
when more than half of its long sessions had room, and its drain is the mean of its sessions'.
Per settings version, `version_evidence` counts the installs of each vote; it is kept current as
each batch changes the sums of the installs it touches (old vote out, new vote in), so the policy
reads one row per version instead of the installs behind it.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, date, datetime

from sqlalchemy.orm import Session

from contracts.frame_histogram import slow_from
from contracts.session_metrics import held_tier, slow_session
from service import store
from service.bins import (
    DRAIN_COLUMNS,
    DRAIN_EDGES,
    FPS_COLUMNS,
    FPS_EDGES,
    FRAME_COLUMNS,
    bin_of,
)
from service.config import ServiceSettings
from service.ladder import TierLadder
from service.store.rollups import INSTALL_SUMS, VOTES, Key3, Key4, Key5

SCALARS = ("sessions", "on_target", "counted", "duration_s", "frames", "slow_frames", "fps_sum",
           "drain_sum", "drain_n", "held_tier", "held_known", "slow_sessions", "vitals_sessions")
DAILY_COLUMNS = (*SCALARS, *FRAME_COLUMNS, *FPS_COLUMNS, *DRAIN_COLUMNS)


def utc_day(t: datetime) -> date:
    return (t if t.tzinfo is None else t.astimezone(UTC)).date()


@dataclass(frozen=True)
class Flags:
    counted: bool
    missed: bool
    long: bool
    room: bool


def flags(r: dict, ladder: TierLadder, cfg: ServiceSettings) -> Flags:
    """What one report says to the policy (module docstring)."""
    names = ladder.names
    idx = names.index(r["tier"]) if r["tier"] in names else -1
    target = r["target_fps"]
    margin = cfg.policy_margin * target
    final = r.get("final_tier")
    fidx = names.index(final) if final in names else idx
    probe = r.get("probe_fps")
    counted = r["duration_s"] >= cfg.policy_min_session_s
    missed = counted and (not r["on_target"] or fidx < idx or (probe is not None and probe < margin))
    long = r["duration_s"] >= cfg.policy_up_min_session_s
    room = False
    if long and r["on_target"] and 0 <= idx < len(names) - 1:
        if probe is None:
            room = fidx > idx
        else:
            # a probe outranks the client's own step up: the client's governor predicts the next
            # tier with the table the game ships (the reference GPU's), so an Adreno 304 on the
            # arena x3 went up from `very-low` (90 FPS x 0.55 = 50 predicted), held 39.0 FPS on
            # `low` (the margin is 1.3 x 30 = 39: half its installs missed) and was stepped down
            # again: a flip-flop. Its own table says 90 x 0.43 = 39, under margin x slack
            room = probe * ladder.up_ratio(idx, r.get("profile_id")) >= margin * cfg.policy_up_slack
    return Flags(counted, missed, long, room)


@dataclass
class Deltas:
    """What a set of reports adds to the rollups and evidence. A daily row's sums are a list in
    `DAILY_COLUMNS` order (`columns` turns them into a row)."""

    daily: dict[Key5, list[float]] = field(default_factory=dict)
    members: dict[Key4, Key5] = field(default_factory=dict)  # each install's daily row
    installs: dict[Key4, dict[str, float]] = field(default_factory=dict)
    last_day: dict[Key4, date] = field(default_factory=dict)

    def merge_installs(self, other: Deltas) -> None:
        for k, v in other.installs.items():
            mine = self.installs.get(k)
            if mine is None:
                self.installs[k] = dict(v)
            else:
                for c in INSTALL_SUMS:
                    mine[c] += v[c]
            day = other.last_day[k]
            self.last_day[k] = max(day, self.last_day.get(k, day))


_S = {c: i for i, c in enumerate(DAILY_COLUMNS)}
_FT0, _FPS0, _DR0 = _S[FRAME_COLUMNS[0]], _S[FPS_COLUMNS[0]], _S[DRAIN_COLUMNS[0]]


def accumulate(rows: Iterable[dict], ladder: TierLadder, cfg: ServiceSettings) -> Deltas:
    d = Deltas()
    slow_at: dict[int, int] = {}  # target FPS -> first slow bucket
    for r in rows:
        day = utc_day(r["received_at"])
        k5: Key5 = (day, r["profile_id"], r["settings_version"], r["tier"], r["app_version"])
        sums = d.daily.get(k5)
        if sums is None:
            sums = d.daily[k5] = [0] * len(DAILY_COLUMNS)
        f = flags(r, ladder, cfg)
        drain = r.get("drain_pct_per_h")
        counts = r["frame_counts"]
        target = r["target_fps"]
        first_slow = slow_at.get(target)
        if first_slow is None:
            first_slow = slow_at[target] = slow_from(target)
        sums[0] += 1  # SCALARS order: sessions, on_target, counted, duration_s, frames, slow_frames, ...
        sums[1] += bool(r["on_target"])
        sums[2] += f.counted
        sums[3] += r["duration_s"]
        sums[4] += r["frames"]
        sums[5] += sum(counts[first_slow:])
        sums[6] += r["avg_fps"]
        sums[_FPS0 + bin_of(FPS_EDGES, r["avg_fps"])] += 1
        if drain is not None:
            sums[7] += drain
            sums[8] += 1
            sums[_DR0 + bin_of(DRAIN_EDGES, drain)] += 1
        # the named session metrics (contracts.session_metrics), computed here once for every page
        sums[9] += held_tier(r["tier"], r.get("final_tier"), ladder.names)
        sums[10] += 1
        slow = slow_session(counts, r.get("first_minute_counts"), target)
        if slow is not None:
            sums[11] += slow
            sums[12] += 1
        for i, c in enumerate(counts):
            if c:
                sums[_FT0 + i] += c
        k4: Key4 = (r["profile_id"], r["app_version"], r["settings_version"], r["install_id"])
        d.members[k4] = k5  # (a settings version serves one tier: k4 and the day give k5)
        inst = d.installs.get(k4)
        if inst is None:
            inst = d.installs[k4] = dict.fromkeys(INSTALL_SUMS, 0)
        inst["sessions"] += 1
        inst["counted"] += f.counted
        inst["missed"] += f.missed
        inst["long"] += f.long
        inst["room"] += f.room
        if drain is not None and f.counted:
            inst["drain_sum"] += drain
            inst["drain_n"] += 1
        last = d.last_day.get(k4)
        if last is None or day > last:
            d.last_day[k4] = day
    return d


def votes(sums: dict[str, float] | None, cfg: ServiceSettings) -> dict[str, int]:
    """One install's vote on its settings version (zeros when it has none)."""
    v = dict.fromkeys(VOTES, 0)
    if not sums:
        return v
    counted, long, dn = int(sums["counted"]), int(sums["long"]), int(sums["drain_n"])
    if counted:
        v["installs"] = 1
        v["missed"] = int(2 * sums["missed"] > counted)
        v["sessions"] = counted
    if long:
        v["long_installs"] = 1
        v["room"] = int(2 * sums["room"] > long)
        v["long_sessions"] = long
    if dn:
        mean = sums["drain_sum"] / dn
        v["drain_installs"] = 1
        v["drain_over"] = int(mean > cfg.policy_max_drain_pct_per_h)
        v["drain_high"] = int(mean > 0.8 * cfg.policy_max_drain_pct_per_h)
    return v


def vote_changes(added: dict[Key4, dict[str, float]], after: dict[Key4, dict[str, float]],
                 cfg: ServiceSettings, sign: int = 1) -> dict[Key3, dict[str, int]]:
    """How the installs' votes moved when `added` was added (sign 1) to reach `after`, or
    removed (sign -1: `after` is then what is removed, down to nothing)."""
    out: dict[Key3, dict[str, int]] = defaultdict(lambda: dict.fromkeys(VOTES, 0))
    for k4, new in after.items():
        if sign > 0:
            old = {c: new[c] - added[k4][c] for c in INSTALL_SUMS}
            before, now = votes(old, cfg), votes(new, cfg)
        else:
            before, now = votes(new, cfg), votes(None, cfg)
        acc = out[k4[:3]]
        for c in VOTES:
            acc[c] += now[c] - before[c]
    return dict(out)


def _daily(s: Session, d: Deltas, added: Counter[Key5]) -> None:
    store.add_daily(s, d.daily, added, DAILY_COLUMNS)


def record(s: Session, rows: list[dict], ladder: TierLadder, cfg: ServiceSettings,
           commit: bool = False) -> None:
    """Add stored reports to the rollups and evidence (same transaction as their insert). An
    install is new to its daily row when the day it played before is older (or it had not played
    this settings version). The rows every batch adds to (a GPU's daily row, its version's votes)
    come last, just before the commit, so that concurrent batches hold their locks briefly;
    `commit`: the transaction is committed with them, in their round trip
    (`store.commit_in_pipeline`: nothing may follow in the transaction)."""
    if not rows:
        return
    d = accumulate(rows, ladder, cfg)
    after, before = store.add_install_sums(s, d.installs, d.last_day)
    added: Counter[Key5] = Counter(
        k5 for k4, k5 in d.members.items() if before[k4] is None or before[k4] < k5[0])
    with store.pipeline(s):  # PostgreSQL: both upserts in one round trip (neither returns rows)
        _daily(s, d, added)
        store.add_votes(s, vote_changes(d.installs, after, cfg))
        if commit:
            store.commit_in_pipeline(s)


def expire_evidence(s: Session, before: date, cfg: ServiceSettings, limit: int) -> int:
    """At most `limit` installs not seen since `before` leave the evidence (their votes are
    withdrawn, in SQL: `store.expire_installs`): evidence is the installs active within the raw
    retention. Returns how many left (fewer than `limit`: none are left to expire)."""
    n, withdrawn = store.expire_installs(s, before, limit, cfg.policy_max_drain_pct_per_h)
    store.add_votes(s, {k: {c: -v for c, v in w.items()} for k, w in withdrawn.items()})
    return n


@dataclass(frozen=True)
class RebuildResult:
    days: int
    reports: int


def rebuild(s: Session, ladder: TierLadder, cfg: ServiceSettings, chunk: int = 20000) -> RebuildResult:
    """Recompute the rollups of every day that still has raw reports, and the evidence, from the
    raw rows, with the functions of `record` (the ingest path). As everything is additive, the
    batches may be cut anyhow: the daily rows are added a chunk at a time, the installs' sums once
    for all days (one upsert per install instead of one per install and day); who played on a day
    is kept in memory, a day at a time. One transaction (ingest waits): the caller commits."""
    store.lock_rollups(s)
    days = store.days_with_reports(s)
    store.clear_from(s, days[0] if days else None)
    evidence = Deltas()
    n = 0
    for day in days:
        seen: set[tuple[Key5, str]] = set()
        for part in store.rows_of_day(s, day, chunk):
            d = accumulate(part, ladder, cfg)
            new = {(k5, k4[3]) for k4, k5 in d.members.items()} - seen
            seen |= new
            _daily(s, d, Counter(k5 for k5, _ in new))
            evidence.merge_installs(d)
            n += len(part)
    after, _ = store.add_install_sums(s, evidence.installs, evidence.last_day)
    store.add_votes(s, vote_changes(evidence.installs, after, cfg))
    return RebuildResult(len(days), n)
