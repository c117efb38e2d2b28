"""Counter-based random numbers: reproducible, independent per key, well distributed."""

from __future__ import annotations

import numpy as np

from simulator import rng


def test_same_key_and_counter_give_the_same_numbers() -> None:
    k = np.array([rng.stream_key(1, "dev", "noise")])
    c = np.arange(1000, dtype=np.uint64)
    assert np.array_equal(rng.uniform(k, c), rng.uniform(k, c))


def test_keys_differ_by_seed_device_and_stream() -> None:
    keys = {rng.stream_key(s, d, st) for s in (0, 1) for d in ("a", "b") for st in ("x", "y")}
    assert len(keys) == 8


def test_uniform_and_normal_moments() -> None:
    ka = np.array([rng.stream_key(7, "d", "a")])
    kb = np.array([rng.stream_key(7, "d", "b")])
    c = np.arange(200_000, dtype=np.uint64)
    u = rng.uniform(ka, c)
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005
    # frame noise as the engine draws it: a quantile table indexed by 12 bits of the hash
    z = rng.NORMAL_TABLE[(rng.hash64(kb, c) >> np.uint64(52)).astype(np.intp)]
    assert abs(z.mean()) < 0.01
    assert abs(z.std() - 1.0) < 0.01
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < 0.01
