"""The arena scene description (`arena.toml`) and where its moving parts are at time t."""

from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

SCENE_FILE = Path(__file__).with_name("arena.toml")

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Floor(_Strict):
    size: float = Field(gt=0)
    uv_repeat: float = Field(gt=0)
    play_radius: float = Field(gt=0)
    lightmap_size: int = Field(ge=16, le=2048)


class Sun(_Strict):
    direction: Vec3
    color: Vec3
    shadow_color: Vec3

    @property
    def dir(self) -> np.ndarray:
        d = np.asarray(self.direction, float)
        return d / np.linalg.norm(d)


class Look(_Strict):
    clear_color: Vec3
    env_intensity: float = Field(ge=0)
    rim_power: float = Field(gt=0)
    rim_color: Vec3


class Prop(_Strict):
    name: str
    center: Vec3
    size: Vec3

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.center) - np.asarray(self.size) / 2

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.center) + np.asarray(self.size) / 2


class Light(_Strict):
    name: str
    center: Vec3
    radius: float = Field(gt=0)
    color: Vec3
    orbit: float = Field(ge=0)
    speed: float


class Effect(_Strict):
    name: str
    follow: str | None = None  # a light's name: the effect rides on it (center is then an offset)
    center: Vec3
    size: float = Field(gt=0)
    phase: float = Field(ge=0, lt=1)


class CameraSpec(_Strict):
    name: str
    eye: Vec3
    target: Vec3
    fov_y: float = Field(gt=1, lt=170)


class Arena(_Strict):
    seed: int
    units: int = Field(ge=0, le=1024)
    floor: Floor
    sun: Sun
    look: Look
    props: list[Prop]
    lights: list[Light] = Field(max_length=4)
    cameras: list[CameraSpec] = Field(min_length=1)
    effects: list[Effect] = []
    effect_duration_s: float = Field(1.6, gt=0)

    @model_validator(mode="after")
    def _follow(self) -> Arena:
        names = {light.name for light in self.lights}
        for e in self.effects:
            if e.follow is not None and e.follow not in names:
                raise ValueError(f"effect {e.name}: follows unknown light {e.follow!r}")
        return self

    def camera(self, name: str) -> CameraSpec:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(f"unknown camera {name!r}; choose one of: {', '.join(c.name for c in self.cameras)}")

    def lights_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions (n, 3), radii (n,), colours (n, 3)) at time t; torches flicker, spells orbit."""
        pos, rad, col = [], [], []
        for k, light in enumerate(self.lights):
            a = light.speed * t + k
            p = np.asarray(light.center) + light.orbit * np.array([np.cos(a), 0.0, np.sin(a)])
            flicker = 1.0 + (0.12 * np.sin(11.0 * t + 3 * k) * np.sin(7.3 * t + k) if light.orbit == 0 else 0.0)
            pos.append(p)
            rad.append(light.radius)
            col.append(np.asarray(light.color) * flicker)
        return np.asarray(pos).reshape(-1, 3), np.asarray(rad), np.asarray(col).reshape(-1, 3)

    def effects_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-effect (x, y, z, size) and phase in [0, 1): each loops over its flipbook."""
        pos, _, _ = self.lights_at(t)
        names = [light.name for light in self.lights]
        inst, phase = [], []
        for e in self.effects:
            c = np.asarray(e.center, float)
            if e.follow is not None:
                c = c + pos[names.index(e.follow)]
            inst.append([*c, e.size])
            phase.append((t / self.effect_duration_s + e.phase) % 1.0)
        return np.asarray(inst, np.float32).reshape(-1, 4), np.asarray(phase, np.float32)

    def unit_phases(self) -> np.ndarray:
        """Each unit's own offset into its animation clip, seconds: no two march in step."""
        return _unit_paths(self.seed, self.units)[4]

    def units_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-instance (x, z, yaw, animation U) and tint (r, g, b, 1): two armies circling the altar."""
        n = self.units
        ring, speed, phase, wobble, _, team = _unit_paths(self.seed, n)
        a = phase + speed * t
        r = ring + 0.8 * np.sin(wobble * t + phase)
        x, z = r * np.cos(a), r * np.sin(a)
        # facing the direction of travel
        yaw = np.arctan2(-np.sin(a) * speed, np.cos(a) * speed) - np.pi / 2
        inst = np.stack([x, z, yaw, np.full(n, t)], axis=-1)
        tints = np.where(team[:, None] == 0, [0.75, 0.18, 0.15, 1.0], [0.2, 0.35, 0.8, 1.0])
        return inst.astype(np.float32), tints.astype(np.float32)


@lru_cache(maxsize=8)
def _unit_paths(seed: int, n: int) -> tuple[np.ndarray, ...]:
    """The units' fixed path parameters (ring radius, signed speed, phase, wobble, clip offset, team),
    drawn once per scene rather than every frame. Read-only: callers share them."""
    rng = np.random.default_rng(seed)
    team = np.arange(n) % 2
    ring = rng.uniform(4.0, 15.0, n)
    speed = rng.uniform(0.15, 0.35, n) * np.where(team == 0, 1.0, -1.0)
    phase = rng.uniform(0, 2 * np.pi, n)
    wobble = rng.uniform(0.5, 1.5, n)
    clip_offset = np.random.default_rng(seed + 1).uniform(0.0, 10.0, n)
    out = (ring, speed, phase, wobble, clip_offset, team)
    for a in out:
        a.setflags(write=False)
    return out


@lru_cache(maxsize=4)
def load_arena(path: Path = SCENE_FILE) -> Arena:
    with path.open("rb") as fh:
        return Arena.model_validate(tomllib.load(fh))
