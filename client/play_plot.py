"""PNG of a `fidelity play` session: every frame's interval and work time, the budget, and the tier
over time with the governor's phases shaded.

The frame-time axis stops a little above the 99.5th percentile (so the steady frames stay
readable); each frame above it, a tier switch's rebuild hitch say, is drawn as a marker on the top
edge with its time in ms (the `LABELS` longest labelled), so no spike disappears."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from client.play import PlayResult

_PHASE_COLOURS = {"stabilize": "#fde2b8", "search": "#f9c0c0", "capped": "#d6ecd2", "probe": "#d8d8f0",
                  "verify": "#e0d0f0"}
LABELS = 12  # clipped frames labelled with their ms (the longest ones): every one gets a marker


def y_top(intervals_ms: np.ndarray, budget_ms: float) -> float:
    """The frame-time axis' upper limit."""
    top = float(np.percentile(intervals_ms, 99.5)) * 1.15 if intervals_ms.size else 100.0
    return max(top, budget_ms * 1.5)


def clipped_frames(t_s: np.ndarray, intervals_ms: np.ndarray, top_ms: float) -> list[tuple[float, float]]:
    """(session time, interval ms) of the frames above the axis. A frame's work is part of its
    interval, so no work spike is clipped without its interval being marked."""
    over = intervals_ms > top_ms
    return [(float(a), float(b)) for a, b in zip(t_s[over], intervals_ms[over], strict=True)]


def plot_play(res: PlayResult, path: Path) -> list[tuple[float, float]]:
    """Write the PNG; returns the clipped frames it marked on the top edge."""
    t = np.array([f.t_s for f in res.frames])
    iv = np.array([f.interval_ms for f in res.frames])
    work = np.array([f.work_ms for f in res.frames])
    fig, (ax, axt) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, height_ratios=(3, 1.4))
    fig.suptitle(f"fidelity play - {res.governor} on {res.gl.get('renderer', '?')} - served "
                 f"{res.settings.tier} ({res.settings.source}), ended {res.report['final_tier']} "
                 f"at {res.target_fps} FPS target", fontsize=10)
    for a in (ax, axt):
        for ph in res.phases:
            a.axvspan(float(ph["start_s"]), float(ph["end_s"]),  # type: ignore[arg-type]
                      color=_PHASE_COLOURS.get(str(ph["name"]), "#eeeeee"), alpha=0.6, lw=0)
    ax.plot(t, iv, lw=0.7, color="C0", label="frame interval")
    ax.plot(t, work, lw=0.7, color="C1", alpha=0.8, label="work (render + finish)")
    budget = 1000.0 / res.target_fps
    ax.axhline(budget, color="k", ls="--", lw=0.8, label=f"{res.target_fps} FPS budget")
    ax.axhline(budget / 1.3, color="k", ls=":", lw=0.8, label="budget / 1.3 (the 30 % headroom)")
    top = y_top(iv, budget)
    ax.set_ylim(0, top)
    clipped = clipped_frames(t, iv, top)
    if clipped:
        ax.plot([c[0] for c in clipped], [top] * len(clipped), ls="", marker="v", ms=6, color="C3",
                clip_on=False, label=f"frame over {top:.0f} ms (its ms)")
        for ct, ms in sorted(clipped, key=lambda c: -c[1])[:LABELS]:
            ax.annotate(f"{ms:.0f}", (ct, top), fontsize=7, color="C3", xytext=(0, 4),
                        textcoords="offset points", ha="center", annotation_clip=False)
    ax.set_ylabel("ms")
    ax.legend(loc="upper right", fontsize=8)
    ticks = res.ticks
    if ticks:
        tt = [0.0] + [k.obs.t_s for k in ticks]
        tiers = [ticks[0].tier_before] + [k.tier_before for k in ticks]
        axt.step(tt, tiers, where="pre", color="C3", lw=1.2)
    for s in res.switches:
        axt.annotate(f"{s.build_ms:.0f} ms", (s.t_s, res.tier_names.index(s.to_tier)), fontsize=7,
                     xytext=(3, 3), textcoords="offset points")
    axt.set_yticks(range(len(res.tier_names)), res.tier_names, fontsize=7)
    axt.set_ylim(-0.4, len(res.tier_names) - 0.6)
    axt.set_ylabel("tier")
    axt.set_xlabel("session time (s); shading: " + ", ".join(dict.fromkeys(str(p["name"]) for p in res.phases))
                   + "; tier switches labelled with their rebuild time")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return clipped
