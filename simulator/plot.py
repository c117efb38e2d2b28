"""PNG of one run: FPS (and tier), GPU clock, temperatures and battery over time, phases marked."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from simulator.engine import DeviceRun
from simulator.workload import game_workload

_PHASE_COLOURS = {
    "stabilize": "#fde2b8", "search": "#f9c0c0", "capped": "#d6ecd2", "probe": "#d8d8f0",
    "verify": "#e0d0f0", "fixed": "#eeeeee", "feedback": "#eeeeee", "headroom": "#eeeeee",
}


def plot_run(run: DeviceRun, result: dict[str, object], path: Path) -> None:
    tl = run.timeline
    minutes = tl.t_s / 60.0
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    title = (f"{result['device']} - governor {result['governor']} - seed {result['seed']} - "
             f"target {result['target_fps']} FPS, tier {result['chosen_tier']}")
    fig.suptitle(title)
    for ax in axes:
        for ph in result["phases"]:  # type: ignore[union-attr]
            ax.axvspan(ph["start_s"] / 60.0, ph["end_s"] / 60.0,
                       color=_PHASE_COLOURS.get(ph["name"], "#eeeeee"), alpha=0.6, lw=0)
    ax = axes[0]
    ax.plot(minutes, tl.fps, lw=0.8, color="C0", label="FPS (1 s)")
    ax.axhline(float(result["target_fps"]), color="k", ls="--", lw=0.8, label="target")  # type: ignore[arg-type]
    ax.set_ylabel("FPS")
    ax2 = ax.twinx()
    ax2.step(minutes, tl.tier, where="post", color="C3", lw=1.0, label="tier")
    names = [t.name for t in game_workload().tiers]
    ax2.set_yticks(range(len(names)), names, fontsize=7)
    ax2.set_ylim(-0.3, len(names) - 0.7)
    ax2.set_ylabel("tier", color="C3")
    ax.legend(loc="upper right", fontsize=8)
    axes[1].plot(minutes, tl.clock_mhz, lw=0.8, color="C1")
    axes[1].set_ylabel("GPU clock (MHz)")
    axes[2].plot(minutes, tl.soc_c, lw=0.8, color="C3", label="SoC")
    axes[2].plot(minutes, tl.skin_c, lw=0.8, color="C2", label="skin")
    axes[2].axhline(run.device.thermal.throttle_c, color="C3", ls=":", lw=0.8, label="throttle")
    axes[2].set_ylabel("temperature (C)")
    axes[2].legend(loc="lower right", fontsize=8)
    axes[3].plot(minutes, tl.battery_pct, lw=0.8, color="C4")
    axes[3].set_ylabel("battery (%)")
    axes[3].set_xlabel("time (min); shading: " + ", ".join(
        sorted({str(p["name"]) for p in result["phases"]})))  # type: ignore[union-attr]
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
