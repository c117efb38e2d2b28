"""Counter-based random numbers: value = hash(key, counter).

Every device of a run draws from its own key (seed, profile id), indexed by its own frame or tick
counter, so a device's numbers do not depend on which other devices share the batch, and the
whole batch is drawn with vectorised numpy (splitmix64 finaliser)."""

from __future__ import annotations

import hashlib

import numpy as np
from scipy.special import ndtri

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def stream_key(seed: int, name: str, stream: str) -> np.uint64:
    digest = hashlib.blake2b(f"{seed}:{name}:{stream}".encode(), digest_size=8).digest()
    return np.uint64(int.from_bytes(digest, "little"))


def hash64(keys: np.ndarray, counters: np.ndarray) -> np.ndarray:
    """64 random bits per (key, counter); `keys` broadcasts against `counters`."""
    with np.errstate(over="ignore"):
        z = keys + counters.astype(np.uint64) * _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def uniform(keys: np.ndarray, counters: np.ndarray) -> np.ndarray:
    """Uniform [0, 1) floats."""
    return (hash64(keys, counters) >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


# 4096 standard-normal quantiles: a frame's noise is one table lookup on 12 of its hash bits
# (the tails are cut at +-3.6 sigma, which sub-frame noise does not need).
NORMAL_TABLE = ndtri((np.arange(4096) + 0.5) / 4096.0)
