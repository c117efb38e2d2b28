"""Calibration against GFXBench: the fit, its cross-validation, and what it writes."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from device_profiles import load_profiles
from device_profiles.store import DEFAULT_ID, load_file
from simulator.calibrate_job import calibrate_and_write
from simulator.calibration import BENCHMARKS, dataset
from simulator.cost_model import CALIBRATION_FILE, benchmark_fps, load_params
from simulator.workload import reference_workloads


@pytest.fixture(scope="module")
def report():  # type: ignore[no-untyped-def]
    return calibrate_and_write(write=False, loo=True)


def test_fit_meets_its_targets(report) -> None:  # type: ignore[no-untyped-def]
    assert len(report.rows) >= 30
    assert report.median_abs_err < 0.10
    assert report.median_abs_err_loo < 0.20
    assert report.median_abs_err_loo >= report.median_abs_err  # held-out is never easier


def test_each_benchmark_has_its_own_reference_workload_and_scale(report) -> None:  # type: ignore[no-untyped-def]
    refs = reference_workloads()
    assert set(refs) == set(BENCHMARKS)
    assert set(report.params.bench_scale) == set(BENCHMARKS)
    points = {r["benchmark"] for r in report.rows}
    assert points == set(BENCHMARKS)


def test_shipped_calibration_is_the_current_fit(report) -> None:  # type: ignore[no-untyped-def]
    shipped = load_params(CALIBRATION_FILE)
    assert shipped.alu_util == pytest.approx(report.params.alu_util, rel=1e-6)
    for k, v in report.params.efficiency.items():
        assert shipped.efficiency[k] == pytest.approx(v, rel=1e-6), k


def test_gpus_without_benchmarks_still_get_predictions() -> None:
    params = load_params()
    refs = reference_workloads()
    fitted = {pt.profile.id for pt in dataset(list(load_profiles()))}
    unfitted = [p for p in load_profiles() if p.id not in fitted and p.id != DEFAULT_ID]
    assert len(unfitted) >= 10
    for p in unfitted:
        for b in BENCHMARKS:
            assert benchmark_fps(p, refs[b], params) > 0.5
        assert p.calibration is not None and set(p.calibration.predicted_fps) == set(BENCHMARKS)


def test_predictions_order_gpus_sensibly() -> None:
    params = load_params()
    m31 = reference_workloads()["manhattan31"]
    fps = {p.id: benchmark_fps(p, m31, params) for p in load_profiles()}
    assert fps["adreno-330"] < fps["adreno-530"] < fps["adreno-630"] < fps["adreno-740"]
    assert fps["mali-t880mp4"] < fps["mali-g71mp8"] < fps["mali-g71mp20"]
    assert fps["generic-gles3-low"] < fps["adreno-530"]


def test_calibrate_writes_profiles_and_parameters(profiles_copy: Path, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import simulator.calibrate_job as job
    import simulator.cost_model as cm

    out = tmp_path / "calibration.toml"
    monkeypatch.setattr(job, "save_params", lambda p, r: cm.save_params(p, r, out))
    for f in profiles_copy.glob("*.toml"):  # start from profiles without calibration
        text = f.read_text()
        if "[calibration]" in text:
            f.write_text(text.split("[calibration]")[0])
    assert load_file(profiles_copy / "adreno-530.toml").calibration is None
    report = calibrate_and_write(write=True, loo=False)
    p = load_file(profiles_copy / "adreno-530.toml")
    assert p.calibration is not None
    assert p.calibration.fitted_benchmarks == ["manhattan31", "trex"]
    row = next(r for r in report.rows if r["device"] == "adreno-530" and r["benchmark"] == "trex")
    assert p.calibration.predicted_fps["trex"] == pytest.approx(row["predicted_fps"], abs=0.02)
    with out.open("rb") as fh:
        body = tomllib.load(fh)
    assert body["report"]["points"] == len(report.rows)
    # a second run gives the same files: calibration is deterministic
    first = (profiles_copy / "adreno-530.toml").read_text()
    calibrate_and_write(write=True, loo=False)
    assert (profiles_copy / "adreno-530.toml").read_text() == first
