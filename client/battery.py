"""The battery as the OS reports it (Linux power_supply class), or None where there is none.

A desktop, a server or a CI runner has no battery: its session reports say so with null battery
fields (the service then counts the session toward FPS and never toward battery drain) instead
of inventing a level.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

POWER_SUPPLY = Path("/sys/class/power_supply")


@dataclass(frozen=True)
class BatteryReading:
    percent: float
    charging: bool


def read_battery(root: Path = POWER_SUPPLY) -> BatteryReading | None:
    """The first battery's level and whether it is charging; None without one (or unreadable)."""
    try:
        supplies = sorted(root.iterdir())
    except OSError:
        return None
    for dev in supplies:
        try:
            if (dev / "type").read_text().strip() != "Battery":
                continue
            pct = float((dev / "capacity").read_text().strip())
            status = (dev / "status").read_text().strip() if (dev / "status").exists() else ""
        except (OSError, ValueError):
            continue
        if 0.0 <= pct <= 100.0:
            return BatteryReading(pct, status in ("Charging", "Full"))
    return None
