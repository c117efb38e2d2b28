"""What the demos print as their final state: every GPU's settings for one release, as the
dashboard's `served` entries say a player of that release gets now (its settings and canary)."""

from __future__ import annotations

from typing import Any


def served_text(entry: dict[str, Any]) -> str:
    """A served entry as the demos print it: "low (v4)", "low (v4, canary high to 20 %)"."""
    c = entry.get("canary")
    canary = "" if not c else f", canary {c['tier']} to {100 * c['share']:.0f} %"
    return f"{entry['tier']} (v{entry['settings_version']}{canary})"


def format_final_state(gpus: list[dict[str, Any]], release: str) -> list[str]:
    """Every GPU's final state for `release`, one line per tier and target: what the dashboard JSON
    and each GPU's page say a player of that release gets now."""
    by: dict[tuple[str, int], list[str]] = {}
    for g in gpus:
        e = next(r for r in g["served"] if r["app_version"] == release)
        by.setdefault((e["tier"], e["target_fps"]), []).append(f"{g['profile']} {served_text(e)}")
    return [f"   {tier} at {fps} FPS: " + ", ".join(names)
            for (tier, fps), names in sorted(by.items(), key=lambda kv: (str(kv[0][0]), kv[0][1] or 0))]
