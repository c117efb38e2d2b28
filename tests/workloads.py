"""Synthetic workloads for the simulator's tests: the measured arena made heavier per pixel.

The measured arena is light enough that most of the fleet runs its top tier; the governors'
mechanics (searching down the ladder, stepping down under heat) need a game where the ladder
matters across the fleet (simulator.workload.with_pixel_work).
"""

from __future__ import annotations

from pathlib import Path

import tomli_w

from simulator.workload import game_workload, with_pixel_work


def write_heavier(directory: Path, factor: float) -> str:
    path = directory / f"arena-x{factor:g}.toml"
    doc = with_pixel_work(game_workload(), factor).model_dump(mode="json", exclude_none=True)
    path.write_text(tomli_w.dumps(doc))
    return str(path)
