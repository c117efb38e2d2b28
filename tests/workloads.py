"""Synthetic workloads for the simulator's tests: the measured arena made heavier per pixel.

The measured arena is light enough that most of the fleet runs its top tier; the governors'
mechanics (searching down the ladder, stepping down under heat) need a game where the ladder
matters across the fleet. Scaling the screen passes' coverage by a factor models a game with that
much more pixel work (overdraw, VFX, heavier materials) on the same tier structure.
"""

from __future__ import annotations

from pathlib import Path

import tomli_w

from simulator.workload import Workload, game_workload


def heavier(factor: float, base: Workload | None = None) -> dict[str, object]:
    w = (base or game_workload()).model_dump(mode="json")
    w["name"] = f"{w['name']}-x{factor:g}"
    w["provenance"] = f"tests/workloads.py: the measured arena with screen-pass coverage x{factor:g}"
    for tier in w["tiers"]:
        for p in tier["passes"]:
            if p["target"] == "screen":
                p["coverage"] *= factor
    return w


def write_heavier(directory: Path, factor: float) -> str:
    path = directory / f"arena-x{factor:g}.toml"
    doc = heavier(factor)
    doc = {k: v for k, v in doc.items() if v is not None}
    path.write_text(tomli_w.dumps(doc))
    return str(path)
