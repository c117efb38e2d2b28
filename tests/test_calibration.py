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
    """Issue 12's targets over both sources, old and new points: leave-one-out median |error| at
    most 15 % and max at most 40 %."""
    assert len(report.rows) >= 55
    assert report.median_abs_err < 0.10
    assert report.median_abs_err_loo <= 0.15
    assert report.max_abs_err_loo <= 0.40, sorted(
        report.rows, key=lambda r: -abs(r["loo_error_pct"]))[:3]
    assert report.median_abs_err_loo >= report.median_abs_err  # held-out is never easier


def test_the_year_trend_is_fitted_and_bounded(report) -> None:  # type: ignore[no-untyped-def]
    """Later parts of an architecture series reach more of their peaks: the fit finds a trend of a
    few per cent a year (not a runaway one), and without it the held-out max is worse."""
    from simulator.calibration import calibrate

    assert 1.01 < report.params.year_trend < 1.15
    flat = calibrate([p for p in load_profiles() if p.id != DEFAULT_ID], loo=True, trend_sigma=1e-6)
    assert flat.params.year_trend == pytest.approx(1.0, abs=1e-3)
    assert flat.max_abs_err_loo > report.max_abs_err_loo
    p = next(p for p in load_profiles() if p.id == "adreno-640")
    older = p.model_copy(update={"released": p.released - 2})
    assert report.params.efficiency_of(p) / report.params.efficiency_of(older) == pytest.approx(
        report.params.year_trend**2)


def test_both_sources_are_fitted_and_reported(report) -> None:  # type: ignore[no-untyped-def]
    sources = report.groups("source")
    assert set(sources) == {"review", "aggregate"}
    assert sources["aggregate"]["points"] >= 20
    # aggregator medians of user submissions run below review peaks (shared README: 0.85-1.0x)
    assert 0.8 < report.params.source_factor["aggregate"] < 1.0
    families = report.groups("family")
    assert {"adreno", "mali", "powervr", "apple", "tegra"} <= set(families)
    for g in families.values():
        assert g["loo"]["median_abs_err_pct"] <= 20
    # medians of one or two entries (and a median of mixed configurations, weight 0) are
    # reported against the fit, not fitted
    fitted = {(r["device"], r["benchmark"], r["source"]) for r in report.rows}
    checks = {c["device"] for c in report.cross_checks}
    assert {"mali-g52mp1", "powervr-ge8320"} <= checks
    for pid in ("mali-g52mp1", "powervr-ge8320", "mali-t720mp1"):
        assert (pid, "manhattan30", "aggregate") not in fitted
    assert "mali-t720mp1" in {m["holder"] for m in report.mixes}  # pooled: a cross-check of the mix


def test_every_published_row_is_reported_held_out(report) -> None:  # type: ignore[no-untyped-def]
    """The targets are also reported over every published row, not only the fitting points: a
    fitted row against its point's leave-one-out prediction, an anchored row against its anchor
    shape before anchoring (never its own input), the pooled medians against the fleet mix."""
    from simulator.calibration import shape_profile, target_lines

    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    rows = [(p, r) for p in profiles for r in p.benchmarks]
    pooled = [(p, r) for p, r in rows if r.pools]
    assert len(report.every_row) + len(report.mixes) == len(rows)
    assert len(report.every_row) > 2 * len(report.rows)  # more than the fitting points
    kinds = report.every_row_summary()["kinds"]
    assert kinds["anchored"] == sum(1 for p, r in rows if p.anchor and p.anchor.benchmark == r.benchmark
                                    and not r.pools)
    assert len(report.mixes) == len(pooled)
    params = report.params
    m30 = reference_workloads()["manhattan30"]
    for e in report.every_row:
        if e["kind"] == "anchored":
            p = next(q for q in profiles if q.id == e["device"])
            shape = benchmark_fps(shape_profile(p), m30, params) * params.source_factor[str(e["source"])]
            assert e["held_out_fps"] == pytest.approx(shape, rel=0.02), e
        if e["kind"] == "fitted":
            point = next(r for r in report.rows if (r["device"], r["benchmark"], r["source"])
                         == (e["device"], e["benchmark"], e["source"]))
            assert e["held_out_fps"] == point["loo_predicted_fps"]
    # OK/FAIL per target, and the honest figure fails where a row misses by more than 40 %
    lines = target_lines(report)
    every = report.every_row_summary()
    assert any("every published row" in line for line in lines)
    assert any(line.startswith("FAIL") or " FAIL " in line for line in lines) == (
        every["max_abs_err_pct"] > 40 or every["median_abs_err_pct"] > 15)


def test_pooled_split_reproduces_the_median() -> None:
    from simulator.fleet import mix_prediction, split_pooled

    pred = {"mp1": 2.0, "mp2": 4.0, "mp3": 5.0}
    shares = split_pooled(pred, 2.8)
    assert shares["mp3"] == 0.0 and shares["mp1"] > shares["mp2"] > 0
    assert mix_prediction(pred, shares) == pytest.approx(2.8)
    assert split_pooled(pred, 1.0) == {"mp1": 1.0, "mp2": 0.0, "mp3": 0.0}  # below: the weakest
    assert split_pooled(pred, 9.0)["mp3"] == 1.0
    assert mix_prediction(pred, split_pooled(pred, 4.5)) == pytest.approx(4.5)


def test_default_fleet_splits_mixed_medians_by_the_model(report) -> None:  # type: ignore[no-untyped-def]
    """A median without core count is split so that the mix reproduces it (an even split put a
    third of the 139 Mali-T760 entries on the MP8, predicted at 4x the median)."""
    from simulator.fleet import load_fleet

    weights = {g.profile: g.weight for g in load_fleet("default").gpus}
    for m in report.mixes:
        for pid, share in m["fleet_shares"].items():
            assert weights[pid] >= share * m["samples"] - 0.1, (m["holder"], pid)
        if m["in_range"]:
            assert m["fleet_mix_error_pct"] == pytest.approx(0.0, abs=0.5)
    assert weights["mali-t760mp8"] == 13.0  # its own median only
    assert weights["mali-t720mp1"] > weights["mali-t720mp2"] > weights["mali-t720mp3"]
    t720 = next(m for m in report.mixes if m["holder"] == "mali-t720mp1")
    assert t720["in_range"] and abs(t720["even_split_error_pct"]) > 20


def test_more_entries_weigh_more() -> None:
    from simulator.calibration import samples_weight

    assert samples_weight(1) < samples_weight(3) < samples_weight(50) < 1.0


def test_gpus_whose_results_are_withheld_are_predicted_from_their_specs() -> None:
    """The shared data withholds some GPUs' results: their specs must place them among their
    neighbours (a sanity check of the spec figures through the calibrated model)."""
    params = load_params()
    m30 = reference_workloads()["manhattan30"]
    fps = {p.id: benchmark_fps(p, m30, params) for p in load_profiles()}
    assert 0.8 < fps["adreno-306"] / fps["adreno-304"] < 1.25  # same 24 ALUs at 400 MHz
    assert fps["adreno-505"] < fps["adreno-506"] < fps["adreno-512"]
    assert fps["adreno-616"] < fps["adreno-618"] < fps["adreno-620"] * 1.1
    assert fps["adreno-650"] < fps["adreno-660"] < fps["adreno-740"]
    assert fps["mali-t830mp1"] < fps["mali-t830mp2"] < fps["mali-t880mp4"]
    assert fps["powervr-ge8100"] < fps["powervr-ge8322"] < fps["powervr-gx6250"]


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
    assert shipped.year_trend == pytest.approx(report.params.year_trend, rel=1e-6)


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
    assert p.calibration.fitted_benchmarks == ["manhattan30", "manhattan31", "trex"]
    row = next(r for r in report.rows if r["device"] == "adreno-530" and r["benchmark"] == "trex")
    anchored = load_file(profiles_copy / "adreno-610.toml")
    assert anchored.anchor is not None and anchored.anchor.scale > 0
    assert anchored.fp32_gflops.value == pytest.approx(
        anchored.anchor.shape_fp32_gflops * anchored.anchor.scale, rel=1e-3)
    assert p.calibration.predicted_fps["trex"] == pytest.approx(row["predicted_fps"], abs=0.02)
    with out.open("rb") as fh:
        body = tomllib.load(fh)
    assert body["report"]["points"] == len(report.rows)
    # a second run gives the same files: calibration is deterministic
    first = (profiles_copy / "adreno-530.toml").read_text()
    calibrate_and_write(write=True, loo=False)
    assert (profiles_copy / "adreno-530.toml").read_text() == first
