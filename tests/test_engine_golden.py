"""The fleet engine against its golden outputs (tests/golden/engine_runs.py: recorded from the numpy
engine before the engine was compiled), every case, every figure, governor decision and timeline.

Integers (frames, jank, histograms, tiers, the governors' choices) and the governors' phase and
search records must be identical; floats within a relative 1e-12 (`RTOL`). The compiled engine does
the numpy engine's arithmetic in the same order; the one difference is exp2 (the leakage law), where
numpy's and the compiled code's differ in the last bit: measured, the power, temperatures and
headroom of the recorded cases differ by at most 7e-16 relative, and the rest is bit-identical. A
decision flipped by such a difference would show many orders above the tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from tests.golden.engine_runs import GOLDEN, cases, digest

RTOL = 1e-12
CASES = cases()


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_engine_reproduces_its_golden_outputs(name: str, golden: dict[str, np.ndarray]) -> None:
    got = digest(CASES[name](), timelines=not name.startswith("fleet"))
    want = {k.split("/", 1)[1]: v for k, v in golden.items() if k.startswith(name + "/")}
    assert set(got) == set(want)
    for k, w in want.items():
        g = got[k]
        assert g.shape == w.shape, (k, g.shape, w.shape)
        if w.dtype.kind == "f":
            np.testing.assert_allclose(g, w, rtol=RTOL, atol=0.0, equal_nan=True, err_msg=f"{name}: {k}")
        else:
            assert np.array_equal(g, w), f"{name}: {k}"
