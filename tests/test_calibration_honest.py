"""The calibration judged honestly: the naive baselines on the same points, left one out as the
model is, and the trend prior's rule (one standard error, on cross-validation errors)."""

from __future__ import annotations

import numpy as np
import pytest

from device_profiles import load_profiles
from device_profiles.store import DEFAULT_ID
from simulator import calibration_baselines as naive
from simulator.calibration import calibrate, dataset
from simulator.calibration_prior import TREND_SIGMAS, _pick


@pytest.fixture(scope="module")
def points():  # type: ignore[no-untyped-def]
    return dataset([p for p in load_profiles() if p.id != DEFAULT_ID])


def test_baselines_are_left_one_out(points) -> None:  # type: ignore[no-untyped-def]
    """A point's baseline prediction does not use the point: changing its published figure
    leaves its own prediction where it was (and moves the others' fits)."""
    import dataclasses

    for name in naive.NAMES:
        a = naive.leave_one_out(points, name)
        moved = [dataclasses.replace(points[0], fps=points[0].fps * 3.0), *points[1:]]
        b = naive.leave_one_out(moved, name)
        assert b[0] == pytest.approx(a[0], rel=1e-9)
        assert not np.allclose(a[1:], b[1:])


def test_model_beats_both_naive_baselines(points) -> None:  # type: ignore[no-untyped-def]
    """The calibrated cost model's leave-one-out median and max |error| are below both baselines'
    on the same points (the bench prints them side by side)."""
    report = calibrate([p for p in load_profiles() if p.id != DEFAULT_ID], loo=True)
    errs = np.array([abs(float(r["loo_error_pct"])) for r in report.rows])
    for name in naive.NAMES:
        b = naive.summary(points, naive.leave_one_out(points, name))
        assert np.median(errs) < b["median_abs_err_pct"], name
        assert errs.max() < b["max_abs_err_pct"], name


def test_prior_rule_takes_the_tightest_within_one_standard_error() -> None:
    """The tightest sigma whose CV median is within the noise of the best is chosen; a clearly
    worse tight prior is not."""
    rng = np.random.default_rng(0)
    base = np.abs(rng.normal(10.0, 4.0, 60))
    errs = {s: base + 0.05 * i for i, s in enumerate(TREND_SIGMAS)}  # all within noise
    assert _pick(errs) == TREND_SIGMAS[0]
    errs = {s: base.copy() for s in TREND_SIGMAS}
    errs[TREND_SIGMAS[0]] = base * 2.0  # no trend: far worse on every point
    errs[TREND_SIGMAS[-1]] = base * 0.9  # the loosest: best, by 10 % on every point
    assert _pick(errs) == TREND_SIGMAS[-1]
