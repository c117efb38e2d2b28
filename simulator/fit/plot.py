"""PNG of a fit: predicted vs measured FPS, per row and grouped by GPU (fitted and leave-one-GPU-out)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_fit(rep: dict[str, object], path: Path) -> None:
    rows: list[dict] = sorted(rep["rows"], key=lambda r: (r["profile"], r["line"]))  # type: ignore[arg-type]
    err: dict[str, dict] = rep["error"]  # type: ignore[assignment]
    loo = err["leave_one_gpu_out"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14, max(5.0, 0.32 * len(rows) + 1.5)),
                                 gridspec_kw={"width_ratios": [1, 1.3]})
    title = rep["game"] or Path(str(rep["measurements"])).name
    fig.suptitle(f"{title}: fitted on {rep['base']} x factors; leave-one-GPU-out median |error| "
                 f"{loo['median_abs_pct']} %, max {loo['max_abs_pct']} % ({loo['rows']} rows, "
                 f"{loo['censored_rows']} censored)")

    meas = [r["measured_fps"] for r in rows]
    hi = max(meas + [r["fitted_fps"] for r in rows] + [r["loo_fps"] for r in rows]) * 1.1
    lo = min(meas + [r["fitted_fps"] for r in rows] + [r["loo_fps"] for r in rows]) * 0.9
    ax.fill_between([lo, hi], [lo * 0.9, hi * 0.9], [lo * 1.1, hi * 1.1], color="#eeeeee",
                    label="±10 %")
    ax.plot([lo, hi], [lo, hi], color="#888888", lw=1)
    profiles = sorted({r["profile"] for r in rows})
    colours = {p: plt.get_cmap("tab10")(i % 10) for i, p in enumerate(profiles)}
    for r in rows:
        c = colours[r["profile"]]
        mk = ">" if r["censored"] else "o"
        ax.scatter(r["measured_fps"], r["fitted_fps"], color=c, marker=mk, s=40, zorder=3)
        ax.scatter(r["measured_fps"], r["loo_fps"], facecolors="none", edgecolors=c, marker=mk,
                   s=70, zorder=3)
    for p in profiles:
        ax.scatter([], [], color=colours[p], label=p)
    ax.scatter([], [], color="k", marker="o", s=40, label="fitted")
    ax.scatter([], [], facecolors="none", edgecolors="k", s=70, label="leave-one-GPU-out")
    ax.scatter([], [], color="k", marker=">", s=40, label="at the cap (≥ measured)")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("measured FPS")
    ax.set_ylabel("predicted FPS")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)

    ys = list(range(len(rows)))[::-1]
    for y, r in zip(ys, rows, strict=True):
        c = colours[r["profile"]]
        bx.plot([r["measured_fps"], r["loo_fps"]], [y, y], color=c, lw=1, alpha=0.5)
        bx.scatter(r["measured_fps"], y, color="k", marker=">" if r["censored"] else "s", s=30,
                   zorder=3)
        bx.scatter(r["fitted_fps"], y, color=c, s=30, zorder=3)
        bx.scatter(r["loo_fps"], y, facecolors="none", edgecolors=c, s=60, zorder=3)
    labels = [f"{r['profile']} · {r['device'][:24]} · {r['kind']}" for r in rows]
    bx.set_yticks(ys)
    bx.set_yticklabels(labels, fontsize=7)
    bx.set_xlabel("FPS (black: measured; filled: fitted; open: leave-one-GPU-out)")
    bx.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
