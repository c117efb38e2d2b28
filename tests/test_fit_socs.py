"""The SoC level of the fit (`device_profiles.socs`): a CPU-bound game measured on SoCs with
different single-core scores is recovered and its predictions follow the CPU, two SoCs with one GPU
at different clocks are predicted apart, and the measurements file as studios write it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from device_profiles import get_profile
from device_profiles.socs import (
    REFERENCE_SOC,
    clock_variants,
    costed,
    find_soc,
    soc_level,
    soc_of_device,
    socs,
    socs_of,
)
from governors import REGISTRY, GovernorContext
from simulator import device_model
from simulator.engine import run_batch
from simulator.fit.fleet import predict_socs
from simulator.fit.job import fit_rows
from simulator.fit.measurements import read_measurements
from simulator.fit.model import Factors, scaled_workload
from simulator.run import params
from simulator.tier_rule import choose_tiers
from simulator.workload import game_workload

REPO = Path(__file__).resolve().parents[1]


def test_soc_table_is_sourced_and_maps_gpus() -> None:
    """103 SoCs and the clock variants, every row with its sources; the profiles list their SoCs."""
    assert len(socs()) == 103 and len(clock_variants()) >= 30
    assert all(s.source_urls for s in socs())
    assert {s.soc for s in socs_of("adreno-650")} == {"Snapdragon 865", "Snapdragon 865+",
                                                      "Snapdragon 870"}
    assert find_soc("Qualcomm Snapdragon 865 (SM8250)").soc == "Snapdragon 865"  # type: ignore[union-attr]
    assert soc_of_device("Xiaomi Poco F3").soc == "Snapdragon 870"  # type: ignore[union-attr]
    assert soc_of_device("Samsung Galaxy S7 (Snapdragon 820)").soc == REFERENCE_SOC  # type: ignore[union-attr]
    assert soc_of_device("Nokia 3310") is None
    # the reference SoC's own level changes nothing; a faster CPU's time is the ratio of scores
    ref = get_profile("adreno-530")
    assert costed(ref)[0] is ref
    lvl = soc_level(get_profile("adreno-740"), find_soc("Snapdragon 8 Gen 2"))
    assert lvl is not None and lvl.cpu_time_ratio == pytest.approx(322 / 1475, rel=1e-6)
    # a figure the table lacks is named, and the reference device's SoC's kept
    plus = soc_level(get_profile("adreno-730"), find_soc("Snapdragon 8+ Gen 1"))
    assert plus is not None and plus.gpu_clock_ratio == 1.0 and len(plus.notes) == 2
    assert plus.cpu_time_ratio == pytest.approx(322 / 1204, rel=1e-6)  # the 8 Gen 1's score


# the SoCs the CPU-bound game is "measured" on: phones of one generation with single-core scores
# from 745 (Snapdragon 860) to 1861 (A16), and two SoCs of the Adreno 650 with different CPUs
SOCS = ("Snapdragon 860", "Snapdragon 865", "Snapdragon 870", "Snapdragon 8 Gen 1",
        "Snapdragon 8 Gen 2", "Dimensity 9000", "Exynos 2100", "Apple A16 Bionic")
TRUE = Factors(alu=1.5, tex=1.5, mem=1.5, cpu=12.0)  # about 8-30 ms of CPU a frame on these SoCs


def _measure(truth, names: tuple[str, ...], tier: int, seed: int) -> list[float]:
    profiles = []
    for n in names:
        s = find_soc(n)
        assert s is not None and s.profile_id is not None
        profiles.append(costed(get_profile(s.profile_id), s)[0])
    devices = [device_model.build(p, truth, params()) for p in profiles]
    govs = [REGISTRY["fixed"](GovernorContext(
        tier_names=tuple(t.name for t in truth.tiers), quality=tuple(t.quality for t in truth.tiers),
        nominal_cost=(1.0,) * len(truth.tiers), refresh_hz=d.refresh_hz, tier=tier))
        for d in devices]
    return [float(r.timeline.fps[:5].mean()) for r in run_batch(devices, govs, 0.2, seed)]


def test_cpu_bound_game_follows_the_socs_cpu(tmp_path: Path) -> None:
    """A game CPU-bound on every flagship, measured on 8 SoCs named by the `device` column alone:
    the fit recovers the CPU factor within 10 % and predicts each SoC apart (no wall of identical
    FPS), in the order of their single-core scores; leave one GPU out, it beats the constant."""
    base = game_workload()
    truth = scaled_workload(base, TRUE, "truth", "", "")
    top = len(base.tiers) - 1
    figures = _measure(truth, SOCS, top, seed=1)
    rng = np.random.default_rng(0)
    lines = "".join(f"{n},max,{v * np.exp(rng.normal(0, 0.02)):.2f},240\n"
                    for n, v in zip(SOCS, figures, strict=True))
    path = tmp_path / "cpu.csv"
    path.write_text("device,tier,avg_fps,fps_cap\n" + lines)
    ms = read_measurements(path, base)
    assert [m.soc.soc for m in ms.rows] == [find_soc(n).soc for n in SOCS]  # type: ignore[union-attr]
    res = fit_rows(ms.rows, base, params(), bootstrap=0)
    assert abs(np.log(res.factors.cpu / TRUE.cpu)) < np.log(1.10), res.factors
    fitted = res.fitted_fps
    assert np.max(np.abs(fitted / np.array([m.fps for m in ms.rows]) - 1)) < 0.06
    # every SoC its own figure, ordered as the CPUs are (the A16 fastest, the 860 slowest)
    assert len({round(float(v), 1) for v in fitted}) == len(SOCS)
    scores = [find_soc(n).geekbench5_single for n in SOCS]  # type: ignore[union-attr]
    assert np.argmax(fitted) == int(np.argmax(scores)) and np.argmin(fitted) == int(np.argmin(scores))
    loo = np.median(np.abs(res.loo_fps / np.array([m.fps for m in ms.rows]) - 1))
    base_loo = np.median(np.abs(res.baseline_loo_fps / np.array([m.fps for m in ms.rows]) - 1))
    assert loo < 0.10 and loo < base_loo
    # the fleet at the SoC level: every SoC of these GPUs with a score of its own gets its own
    # FPS, faster with a faster CPU (a SoC without one, the 8+ Gen 1, takes its reference
    # device's and is predicted as it): no wall of identical FPS
    w = scaled_workload(base, res.factors, "fitted", "", "")
    flagships = [get_profile(p) for p in ("adreno-650", "adreno-730", "adreno-740", "apple-a16",
                                           "mali-g710-mc10")]
    per_soc = predict_socs(w, choose_tiers(w, flagships, params()), params())
    cpu = [p.level.cpu_time_ratio for p in per_soc]
    tops = [float(p.prediction.peak_fps[-1]) for p in per_soc]
    assert len({round(c, 4) for c in cpu}) >= 6
    for i in range(len(cpu)):
        for j in range(len(cpu)):
            if cpu[i] < cpu[j] - 1e-3:
                assert tops[i] > tops[j] * 1.01, (cpu[i], cpu[j], tops[i], tops[j])
    assert all(p.prediction.bound_by == "cpu" for p in per_soc)


def test_two_socs_of_one_gpu_at_different_clocks_are_predicted_apart() -> None:
    """The Adreno 650 at 587 MHz (Snapdragon 865) and 670 MHz (865+, 870): a GPU-bound game's
    cold FPS at the 870 is the 865's x the clock ratio on its clocked limits (ALU, texture), within
    what the unclocked DRAM time takes off."""
    # the arena with 20x its shading work: ALU-bound on this GPU (the anchored game is DRAM-bound
    # on it at 1440p, where a clock changes nothing)
    base = scaled_workload(game_workload(), Factors(20.0, 1.0, 1.0, 1.0), "alu-heavy", "", "")
    raw = get_profile("adreno-650")
    (pred,) = choose_tiers(base, [raw], params())
    by = {p.soc: p for p in predict_socs(base, [pred], params())}
    assert set(by) == {"Snapdragon 865", "Snapdragon 865+", "Snapdragon 870"}
    ratio = float(by["Snapdragon 870"].prediction.peak_fps[-1]
                  / by["Snapdragon 865"].prediction.peak_fps[-1])
    assert 1.05 < ratio <= 670 / 587 + 1e-6, ratio
    assert pred.bound_by == "alu" and by["Snapdragon 865"].prediction.bound_by == "alu"


# -- the measurements file as studios write it --------------------------------------------------
def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from fidelity.cli import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_studio_file_devices_aliases_and_columns(tmp_path: Path) -> None:
    """`device` as a SoC name (no gpu), a phone the SoC table lists, a profile's phone or a
    resolution; tier aliases; an unknown column named in a warning."""
    base = game_workload()
    p = tmp_path / "m.csv"
    p.write_text("device,gpu,tier,avg_fps,fps_cap,sustained\n"
                 "Snapdragon 8 Gen 2,,max,50,60,x\n"
                 "Xiaomi Poco F3,,highest,40,60,\n"
                 "Samsung Galaxy S7 (Snapdragon 820),,lowest,30,60,\n"
                 "1600x720,Mali-G52 MC2,low,20,60,\n")
    ms = read_measurements(p, base)
    got = [(m.profile.id, m.tier_name, m.resolution, None if m.soc is None else m.soc.soc)
           for m in ms.rows]
    assert got[0][:2] == ("adreno-740", "ultra") and got[0][3] == "Snapdragon 8 Gen 2"
    assert got[1][:2] == ("adreno-650", "ultra") and got[1][3] == "Snapdragon 870"
    assert got[2] == ("adreno-530", "very-low", (2560, 1440), "Snapdragon 820")
    assert got[3][:3] == ("mali-g52mc2", "low", (1600, 720))
    assert any("'sustained'" in w and "not read" in w for w in ms.warnings)
    # the SoC rows name no profile device: costed at the reference device's resolution, and said so
    assert any("lines 2, 3" in w for w in ms.warnings)


@pytest.mark.parametrize(("text", "needle"), [
    ("gpu,fps\nadreno-530,30\n", "no FPS column: give avg_fps or sustained_fps (the file's "
     "columns: 'gpu', 'fps')"),
    ("device,avg_fps\nSnapdragon 8 Gen 2,30\n", None),
    ("device,gpu,avg_fps\nSnapdragon 8 Gen 2,adreno-650,30\n", "ships the Adreno 740"),
    ("device,avg_fps\nNokia 3310,30\n", "no gpu"),
])
def test_studio_file_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                              needle: str | None) -> None:
    p = tmp_path / "m.csv"
    p.write_text(text)
    if needle is None:
        assert read_measurements(p, game_workload()).rows[0].profile.id == "adreno-740"
        return
    rc, _, err = _main(capsys, "workload", "fit", "--measurements", str(p), "--out",
                         str(tmp_path / "g.toml"), "--bootstrap", "0")
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_example_file_fits_as_the_readme_says(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """`examples/my_phones.csv` (an example, labelled so in its rows) fits from the README's first
    command; the JSON ranks every model and baseline, left one GPU out, and names the chosen."""
    ex = REPO / "examples" / "my_phones.csv"
    assert all("EXAMPLE" in line for line in ex.read_text().splitlines()[1:])
    rc, out, err = _main(capsys, "workload", "fit", "--measurements", str(ex), "--out",
                         str(tmp_path / "my_game.toml"), "--bootstrap", "0", "--json")
    assert rc == 0, err
    rep = json.loads(out)
    names = {e["name"] for e in rep["ranking"]}
    assert names == {"benchmark", "benchmark+limit", "level", "level+cpu", "full", "constant",
                     "nearest_ratio", "mean_ratio", "guess-constant", "guess-mean-ratio",
                     "guess-nearest-ratio"}
    meds = [e["median_abs_pct"] for e in rep["ranking"]]
    assert meds == sorted(meds)
    assert sum(e["chosen"] for e in rep["ranking"]) == 1
    chosen = next(e for e in rep["ranking"] if e["chosen"])
    assert chosen["name"] == rep["model_selection"]["chosen"]
    vs = rep["error"]["skill"]
    assert vs["beats_every_baseline"] == all(
        chosen["median_abs_pct"] < e["median_abs_pct"] for e in rep["ranking"]
        if e["kind"] == "baseline")
    # every row that names a phone or SoC is costed on its SoC (the resolution row names none)
    assert all((r["soc"] is not None) == (re.fullmatch(r"\d+x\d+", r["device"]) is None)
               for r in rep["rows"])
    # the fitted file is the chosen model's
    assert rep["model_selection"]["chosen"] in (tmp_path / "my_game.toml").read_text()
    # the one-standard-error rule: the chosen one's error within one standard error of the lowest
    # candidate's, and no simpler candidate (`model.CHOICES` order) is
    models = rep["model_selection"]["models"]
    lowest = min(models, key=lambda k: models[k]["leave_one_gpu_out"]["median_abs_pct"])
    bound = models[lowest]["leave_one_gpu_out"]["median_abs_pct"] + models[lowest]["standard_error"]
    order = list(models)
    assert chosen["median_abs_pct"] <= bound + 0.11  # the JSON's figures are rounded to 0.1
    assert all(models[k]["leave_one_gpu_out"]["median_abs_pct"] > bound - 0.11
               for k in order[:order.index(chosen["name"])])
    assert rep["model_selection"]["reliable"] is None  # judged only with --nested


def test_nested_selection_never_sees_the_held_out_gpu() -> None:
    """`--nested`: each GPU's rows are predicted by the candidate that the whole selection, run
    without that GPU, chose, fitted without it; rerunning the selection on the other GPUs by hand
    gives the same choice and prediction."""
    from simulator.fit.job import select

    base = game_workload()
    ms = read_measurements(REPO / "examples" / "my_phones.csv", base)
    keep = sorted({m.profile.id for m in ms.rows})[:5]
    rows = [m for m in ms.rows if m.profile.id in keep]
    sel = select(rows, base, params(), bootstrap=0, nested=True)
    assert sel.nested_fps is not None and sel.nested_chosen is not None
    assert set(sel.nested_chosen) == set(keep)
    gpus = np.array([m.profile.id for m in rows])
    for g in keep:
        held = gpus == g
        np.testing.assert_array_equal(sel.nested_fps[held],
                                      sel.fits[sel.nested_chosen[g]].loo_fps[held])
    g = keep[0]
    alone = select([m for m in rows if m.profile.id != g], base, params(), bootstrap=0)
    assert alone.chosen == sel.nested_chosen[g]
    from simulator.fit import report

    ranked = report.ranking(sel)
    assert [e["kind"] for e in ranked].count("selection") == 1
    # reliable: the selection left one GPU out within a point of the best baseline, or better
    assert sel.nested_score is not None
    assert sel.reliable == (sel.nested_score <= min(sel.baseline_scores.values()) + 1.0)
    vs = report.versus_baselines(sel)
    assert vs["trust"] == ("fit" if sel.reliable else "best_baseline")


def _rows(n_gpus: int, per: int = 2) -> list:
    from simulator.fit.measurements import Measurement

    p = get_profile("adreno-530")
    return [Measurement(2 + i, f"g{i // per}", p.model_copy(update={"id": f"g{i // per}"}),
                        "benchmarks", "", (1920, 1080), "given", 4, "ultra", "peak", 30.0, None,
                        None, False) for i in range(n_gpus * per)]


def test_one_standard_error_rule() -> None:
    """The simplest candidate within one standard error (of the lowest error, GPUs resampled) of
    the lowest error is chosen: a richer candidate better on median by less than that noise does
    not win, one better on every row by far does; and nothing overrides the rule (the lowest is not
    taken for being lowest)."""
    from simulator.fit.job import choose, gpu_resample_counts, median_se

    rows = _rows(8)
    rng = np.random.default_rng(0)
    simple = np.abs(rng.normal(10.0, 3.0, len(rows)))
    # better on median, but by 4.5 points on half the GPUs and 4 worse on the others: which half a
    # resample draws decides it
    noisy = np.abs(simple + np.where(np.arange(len(rows)) // 2 < 4, 4.0, -4.5))
    clear = simple * 0.4  # better on every row
    assert np.median(noisy) < np.median(simple)
    chosen, why, se = choose({"a": simple, "b": noisy}, rows)
    assert np.median(simple) <= np.median(noisy) + se["b"]  # within the lowest's one SE
    assert chosen == "a" and "one-standard-error rule" in why and "within" in why
    assert se["b"] == median_se(noisy, gpu_resample_counts(rows)) > 0
    chosen, why, se = choose({"a": simple, "b": clear}, rows)
    assert np.median(simple) > np.median(clear) + se["b"]
    assert chosen == "b"
    # the order decides among candidates within the bound: the first one, not the lowest
    chosen, _, _ = choose({"b": noisy, "a": simple}, rows)
    assert chosen == "b"
    chosen, _, _ = choose({"c": clear, "a": simple, "b": noisy}, rows)
    assert chosen == "c"
    # a candidate with no uncensored error (all NaN) is never chosen, nor the lowest
    chosen, _, _ = choose({"n": np.full(len(rows), np.nan), "a": simple}, rows)
    assert chosen == "a"


def test_choices_order() -> None:
    """The candidates are ordered by complexity, as `choose` needs: the constant, the mean ratio,
    the fitted models by free parameters, and the one-level-per-GPU nearest phone last."""
    from simulator.fit.model import CHOICES

    assert CHOICES[0].guess == "constant" and CHOICES[-1].per_gpu
    fitted = [m.parameters for m in CHOICES if m.guess is None]
    assert fitted == sorted(fitted)
