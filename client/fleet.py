"""The closed loop: simulated devices as real HTTP clients of the service (no service import).

Per round, every (GPU, install) fetches its settings at game start (with its install id: a staged
rollout answers by the install's arm), plays a session with the `fidelity` governor starting from
them, and posts its analytics; then the server recomputes."""

from __future__ import annotations

import itertools
import time
from collections import Counter
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

import httpx
import numpy as np

from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from contracts.workload import Workload
from device_profiles.model import GpuProfile
from governors import Prior
from simulator.engine import HIST_BIN_MS, DeviceRun
from simulator.run import RunConfig, simulate_many, summarize
from simulator.workload import DEFAULT_GAME, game_workload

APP_VERSION = "fidelity-sim"  # the release the simulated installs play (settings are per release)


@dataclass
class RoundRow:
    tier: str  # what most installs were served
    version: int
    target_fps: int
    on_target_pct: list[float] = field(default_factory=list)
    drain: list[float] = field(default_factory=list)
    canary: int = 0  # installs served a rollout's canary


def renderer_string(p: GpuProfile) -> str:
    return p.renderer_strings[0] if p.renderer_strings else p.id


def histogram(run: DeviceRun, first_minute: bool = False) -> dict[str, list]:
    """The session's frame times (`first_minute`: those of its first minute only) in the service's
    fixed layout (its edges are multiples of the simulator's 0.25 ms bins, so this is exact; the
    simulator's last bin, 400 ms and over, lands in the 250-500 ms bucket)."""
    hist = run.hist_first_minute if first_minute else run.hist
    assert hist is not None
    edges_bins = [round(e / HIST_BIN_MS) for e in FRAME_TIME_EDGES_MS] + [len(hist)]
    counts = [int(hist[a:b].sum()) for a, b in itertools.pairwise(edges_bins)]
    return {"edges_ms": list(FRAME_TIME_EDGES_MS), "counts": counts}


def thermal_samples(run: DeviceRun, every_s: int = 30) -> list[dict]:
    out = []
    for i in range(every_s - 1, len(run.timeline.t_s), every_s):
        h = float(run.timeline.headroom[i])
        status = 0 if h < 0.7 else 1 if h < 0.85 else 2 if h < 0.95 else 3 if h < 1.0 else 4
        out.append({"t_s": float(run.timeline.t_s[i]), "headroom": round(h, 3), "status": status})
    return out


def report(run: DeviceRun, cfg: RunConfig, served: dict, install: str, rnd: int,
           w: Workload | None = None, ended_at: datetime | None = None) -> dict:
    """One simulated session as the game posts it; it ended at `ended_at` (now by default), so
    it started `cfg.minutes` before: a report that says when it started cannot be replayed after
    the service's raw retention."""
    s = summarize(run, cfg)
    duration = cfg.minutes * 60.0
    started = (ended_at or datetime.now(UTC)) - timedelta(seconds=duration)
    g = run.governor
    w = w or game_workload(cfg.workload)
    served_idx = w.tier_index(served["tier"])
    measured = getattr(g, "measured", {})
    return {
        "session_id": f"{install}-r{rnd}-s{cfg.seed}",
        "install_id": install,
        "gpu": served["gpu"],
        "device_model": run.device.profile.device.name[:128],
        "tier": served["tier"],
        "settings_version": served["settings_version"],
        "started_at": started.isoformat(),
        "duration_s": duration,
        "avg_fps": s["summary"]["avg_fps"],  # type: ignore[index]
        "target_fps": served["target_fps"],
        "frame_time_histogram": histogram(run),
        **({"first_minute_histogram": histogram(run, first_minute=True)}
           if run.hist_first_minute is not None else {}),
        "battery_start_pct": 100.0,
        "battery_end_pct": round(max(run.battery_end_pct, 0.0), 3),
        "charging": False,
        "thermal": thermal_samples(run),
        "final_tier": str(s["chosen_tier"]),
        "probe_fps": round(float(measured[served_idx]), 2) if served_idx in measured else None,
        "os": "simulated",
        "app_version": APP_VERSION,
    }


def _call(client: httpx.Client, method: str, url: str, **kw: object) -> httpx.Response:
    """Requests are idempotent here (GETs, and ingest is keyed on session id): retry with back-off."""
    delay = 0.2
    for attempt in range(6):
        try:
            r = client.request(method, url, **kw)  # type: ignore[arg-type]
            if r.status_code < 500 and r.status_code != 429:
                return r
        except httpx.TransportError:
            if attempt == 5:
                raise
        time.sleep(delay)
        delay *= 2
    return r


def install_id(profile_id: str, k: int) -> str:
    return f"{profile_id}-i{k}"


def run_loop(server: str, profiles: list[GpuProfile], rounds: int, installs: int, minutes: float,
             seed: int, api_key: str, admin_token: str | None,
             log: object = print, workload: str = DEFAULT_GAME,
             rollouts: bool = False, first_round: int = 0) -> dict[str, list[RoundRow]]:
    """`rollouts`: each round line counts the rollouts started (as it does anyway when one starts).
    `first_round`: play rounds `first_round`..`rounds` - 1 only (the rest of a loop paused between)."""
    table: dict[str, list[RoundRow]] = {p.id: [] for p in profiles}
    w = game_workload(workload)
    with httpx.Client(base_url=server.rstrip("/"), timeout=30.0) as client:
        for rnd in range(first_round, rounds):
            served: dict[tuple[str, int], dict] = {}  # per install: its arm of a rollout, if any
            for p in profiles:
                for k in range(installs):
                    r = _call(client, "GET", "/v1/settings",
                              params={"gpu": renderer_string(p), "device_model": p.device.name,
                                      "app_version": APP_VERSION, "install_id": install_id(p.id, k)})
                    r.raise_for_status()
                    served[(p.id, k)] = r.json()
                answers = [served[(p.id, k)] for k in range(installs)]
                most = Counter((a["tier"], a["settings_version"], a["target_fps"]) for a in answers)
                (tier, version, target), _ = most.most_common(1)[0]
                table[p.id].append(RoundRow(tier, version, target, canary=sum(
                    1 for a in answers if (a.get("rollout") or {}).get("arm") == "canary")))
            reports = []
            for k in range(installs):
                cfg = RunConfig(governor="fidelity", minutes=minutes, seed=seed + 1000 * rnd + k,
                                workload=workload)
                priors = {p.id: Prior(w.tier_index(served[(p.id, k)]["tier"]),
                                      int(served[(p.id, k)]["target_fps"])) for p in profiles}
                for run in simulate_many(profiles, cfg, priors):
                    pid = run.device.id
                    rep = report(run, cfg, served[(pid, k)], install_id(pid, k), rnd, w)
                    reports.append(rep)
                    table[pid][-1].on_target_pct.append(
                        100.0 * run.on_target_ms / run.total_ms if run.total_ms else 0.0)
                    table[pid][-1].drain.append(
                        100.0 * run.energy_j / (minutes * 60.0) / run.device.battery_wh)
            for i in range(0, len(reports), 200):
                r = _call(client, "POST", "/v1/analytics/sessions",
                          json={"sessions": reports[i : i + 200]}, headers={"X-Api-Key": api_key})
                r.raise_for_status()
            changed: list[dict] = []
            staged: list[dict] = []
            if admin_token:
                r = _call(client, "POST", "/v1/admin/recompute",
                          headers={"Authorization": f"Bearer {admin_token}"})
                r.raise_for_status()
                changed = r.json()["changed"]
                staged = [x for x in r.json().get("rollouts", []) if x.get("look") or x["action"] != "collect"]
            # a started rollout's canary version is in `changed` too, but it is served to the canary
            # alone: what everyone gets did not change
            started = sum(1 for c in changed if c.get("rollout") is not None)
            log(f"round {rnd + 1}/{rounds}: {len(reports)} sessions posted, "  # type: ignore[operator]
                + (f"{started} rollouts started, " if rollouts or started else "")
                + f"{len(changed) - started} settings changed"
                + "".join(f"\n  {c['profile']}: {c['from_tier']} -> {c['to_tier']} ({c['reason']})"
                          for c in changed)
                + "".join(f"\n  rollout {x['rollout']} ({x['profile']}): {x['reason']}" for x in staged))
    return table


def format_table(table: dict[str, list[RoundRow]]) -> str:
    rounds = max(len(v) for v in table.values())
    head = f"{'gpu':20}" + "".join(f" | r{i + 1} tier      on% batt%/h" for i in range(rounds))
    lines = [head, "-" * len(head)]
    for pid, rows in table.items():
        cells = "".join(
            f" | {r.tier + (f'+{r.canary}c' if r.canary else ''):9} {np.mean(r.on_target_pct):5.1f} "
            f"{np.mean(r.drain):7.1f}" for r in rows)
        lines.append(f"{pid:20}{cells}")
    return "\n".join(lines)
