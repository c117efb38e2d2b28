"""Synthetic workloads for the simulator's tests: the measured arena made heavier per pixel.

The measured arena is light enough that most of the fleet runs its top tier; the governors'
mechanics (searching down the ladder, stepping down under heat) need a game where the ladder
matters across the fleet (simulator.workload.with_pixel_work).
"""

from __future__ import annotations

from pathlib import Path

from simulator.workload import game_workload, save_workload, with_pixel_work


def write_heavier(directory: Path, factor: float) -> str:
    return str(save_workload(with_pixel_work(game_workload(), factor), directory / f"arena-x{factor:g}.toml"))
