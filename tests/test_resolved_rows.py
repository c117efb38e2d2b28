"""Every published row through the resolver (simulator.resolved_rows, bench/calibration.py's last
tables): per match kind, the largest over-predictions first, and the profiles far off their rows."""

from __future__ import annotations

import pytest

from device_profiles import load_profiles, match
from device_profiles.store import DEFAULT_ID
from simulator.calibration import FitReport, calibrate
from simulator.cost_model import benchmark_fps
from simulator.resolved_rows import over_predictions, per_kind, profile_spread, resolved_rows
from simulator.workload import reference_workloads


@pytest.fixture(scope="module")
def report() -> FitReport:
    return calibrate([p for p in load_profiles() if p.id != DEFAULT_ID], loo=True)


@pytest.fixture(scope="module")
def rows(report: FitReport) -> list[dict[str, object]]:
    return resolved_rows(report, [p for p in load_profiles() if p.id != DEFAULT_ID])


def test_every_published_row_is_there_once(rows: list[dict[str, object]]) -> None:
    published = sum(len(p.benchmarks) for p in load_profiles() if p.supported or p.benchmarks)
    unsupported = sum(len(p.benchmarks) for p in load_profiles()
                      if p.benchmarks and match(p.renderer_strings[0]).profile is None)
    assert len(rows) == published - unsupported >= 150


def test_each_row_is_predicted_for_the_answer_its_string_gets(report: FitReport,
                                                             rows: list[dict[str, object]]) -> None:
    held = {(r["device"], r["benchmark"], r["source"], r["published_fps"]): r["held_out_fps"]
            for r in report.every_row}
    refs = reference_workloads()
    checked_other = 0
    for r in rows:
        m = match(r["string"])
        assert (r["answer"], r["kind"]) == (m.profile_id, m.kind)
        key = (r["profile"], r["benchmark"], r["source"], r["published_fps"])
        if r["answer"] == r["profile"] and not r["anchored"] and key in held:
            assert r["predicted_fps"] == held[key]  # held out, as the calibration reports it
        elif r["answer"] != r["profile"]:
            factor = report.params.source_factor[str(r["source"])]
            want = benchmark_fps(m.profile, refs[str(r["benchmark"])], report.params) * factor  # type: ignore[arg-type]
            assert r["predicted_fps"] == pytest.approx(want, abs=0.01)
            checked_other += 1
        implied = float(r["published_fps"]) * (1 + float(r["error_pct"]) / 100)  # type: ignore[arg-type]
        assert implied == pytest.approx(float(r["predicted_fps"]), rel=5e-3, abs=0.02)  # both rounded  # type: ignore[arg-type]
    assert checked_other >= 20  # the larger configurations' rows, through their bare strings


def test_per_kind_and_the_over_predictions(rows: list[dict[str, object]]) -> None:
    kinds = per_kind(rows)
    assert set(kinds) >= {"exact", "family", "scaled", "default"}
    assert kinds["exact"]["rows"] > kinds["family"]["rows"] > kinds["scaled"]["rows"] > 0
    assert kinds["default"]["rows"] == 0  # every profile's own string resolves to a profile
    # a bare string is the smallest configuration: its answers run under the larger ones' rows
    assert float(kinds["scaled"]["median_err_pct"]) < 0 and float(kinds["family"]["median_err_pct"]) < 0  # type: ignore[arg-type]
    assert sum(int(k["anchored_left_out"]) for k in kinds.values()) >= 30  # type: ignore[call-overload]
    over = over_predictions(rows)
    errs = [float(r["error_pct"]) for r in over]  # type: ignore[arg-type]
    assert errs == sorted(errs, reverse=True) and min(errs) > 0 and len(over) == 12
    assert not any(r["anchored"] for r in over)
    assert max(errs) == kinds["exact"]["max_over_pct"] or max(errs) == max(
        float(k.get("max_over_pct", 0)) for k in kinds.values())  # type: ignore[arg-type]


def test_profiles_far_off_their_rows_say_what_it_points_at(report: FitReport) -> None:
    spread = {s["profile"]: s for s in profile_spread(report)}
    assert "adreno-420" in spread and "trex" in str(spread["adreno-420"]["diagnosis"])  # T-Rex alone over
    assert "anchored" in str(spread["adreno-430"]["diagnosis"])  # its shape, the lookup table, 37 % over
    for s in spread.values():
        errs = s["median_error_pct"].values()  # type: ignore[attr-defined]
        assert max(abs(e) for e in errs) > 25 or float(s["spread_pts"]) > 25  # type: ignore[arg-type]


def test_configurations_of_one_model_are_set_side_by_side(report: FitReport) -> None:
    from simulator.resolved_rows import sibling_spread

    sib = {s["model"]: s for s in sibling_spread(report, list(load_profiles()))}
    g71 = sib["mali g71"]["configurations"]
    assert list(g71) == ["mali-g71mp2", "mali-g71mp8", "mali-g71mp20"]  # by cores
    assert g71["mali-g71mp2"]["median_error_pct"] is None  # type: ignore[index]  (no row of its own)
    t628 = sib["mali t628"]
    errs = [c["median_error_pct"] for c in t628["configurations"].values()]  # type: ignore[attr-defined]
    assert t628["spread_pts"] == pytest.approx(max(errs) - min(errs), abs=0.05)
    assert all(len(s["configurations"]) >= 2 for s in sib.values())  # type: ignore[arg-type]
