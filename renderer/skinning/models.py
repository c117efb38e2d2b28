"""Which skinned model a name means: the shared glTF assets, the generated rigs, or a file path.

Assets come from `FIDELITY_ASSETS` (default `../shared/assets` beside the checkout; see its
ATTRIBUTION.md: CC-BY 4.0, credit Cesium, never copied into the repository), in its `gltf/` folder.
`arena_unit()` is the arena's unit: CesiumMan when the assets are there, else the generated unit.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from renderer.skinning import rigs
from renderer.skinning.gltf import GltfError, SkinnedModel, load

REPO = Path(__file__).resolve().parents[2]
ASSET_MODELS = ("CesiumMan", "RiggedSimple")
GENERATED: dict[str, Callable[[], rigs.Rig]] = {
    "unit": rigs.unit_rig, "twist": rigs.twist_rig, "chain": rigs.chain_rig,
}
CREDIT = "CesiumMan, RiggedSimple: CC-BY 4.0, Cesium (Khronos glTF sample models)"


def assets_dir() -> Path:
    return Path(os.environ.get("FIDELITY_ASSETS", REPO.parent / "shared" / "assets"))


def asset_path(name: str) -> Path:
    return assets_dir() / "gltf" / f"{name}.glb"


def available() -> list[str]:
    """Model names that resolve here: the assets found plus every generated rig."""
    return [n for n in ASSET_MODELS if asset_path(n).is_file()] + list(GENERATED)


@lru_cache(maxsize=16)
def _cached(key: str) -> SkinnedModel:
    if key in GENERATED:
        return rigs.load(GENERATED[key]())
    return load(key)


def resolve(name_or_path: str) -> SkinnedModel:
    """A name (CesiumMan, RiggedSimple, unit, twist, chain) or a .glb/.gltf path -> model; else GltfError."""
    if name_or_path in GENERATED:
        return _cached(name_or_path)
    if name_or_path in ASSET_MODELS:
        path = asset_path(name_or_path)
        if not path.is_file():
            raise GltfError(f"{name_or_path}: not found at {path} (set FIDELITY_ASSETS to the shared assets "
                            f"folder, or use a generated model: {', '.join(GENERATED)})")
        return _cached(str(path.resolve()))
    path = Path(name_or_path)
    if path.suffix.lower() not in (".glb", ".gltf"):
        raise GltfError(f"{name_or_path!r}: not a model name ({', '.join(ASSET_MODELS + tuple(GENERATED))}) "
                        "nor a .glb/.gltf path")
    return _cached(str(path.resolve()))


def arena_unit() -> SkinnedModel:
    """CesiumMan where the shared assets exist, else the generated low-poly unit (same loader path)."""
    return resolve("CesiumMan") if asset_path("CesiumMan").is_file() else resolve("unit")
