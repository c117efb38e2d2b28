"""`fidelity workload fit`: recovering a synthetic game, the fitted file being an ordinary workload,
censoring, and the validation on published Genshin Impact frame rates."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from contracts.workload import load_workload, write_workload
from device_profiles import get_profile
from governors import REGISTRY, GovernorContext
from simulator import device_model
from simulator.engine import run_batch
from simulator.fit import report, solve
from simulator.fit.job import constant_loo, fit_rows
from simulator.fit.measurements import Measurement, read_measurements
from simulator.fit.model import FACTORS, Factors, design, peak_weights, scaled_workload
from simulator.fit.presets import preset_tier
from simulator.run import params
from simulator.workload import game_workload

from .conftest import SHARED

# The synthetic game: the arena x known factors away from the shape prior's centre (log-deviations
# from the three GPU factors' mean -0.78, +0.31, +0.47, i.e. 1.6, 0.6 and 0.9 prior sd; CPU x3 is
# 2.2 prior sd from the base), so that a fit the priors carried would miss them.
TRUE = Factors(alu=4.0, tex=12.0, mem=14.0, cpu=3.0)
# 8 GPUs, each played at two tiers chosen so that every factor binds at least 3 uncensored file
# lines at the truth (A = ALU, T = texture, M = DRAM, C = CPU; `test_synthetic_design_binds_...`
# checks it): a 10-minute session (average and second half, under a 60 FPS cap) and a cold start
# (the first 5 s). Three cold starts of fast GPUs at light tiers sit at the cap: censored.
PLAN = (
    ("adreno-420", "ultra", "session"), ("adreno-420", "medium", "cold"),  # A, A
    ("adreno-505", "medium", "session"), ("adreno-505", "very-low", "cold"),  # A, C
    ("mali-g31mp2", "high", "session"), ("mali-g31mp2", "very-low", "cold"),  # A, C
    ("adreno-330", "medium", "session"), ("adreno-330", "very-low", "cold"),  # T, T
    ("mali-g72mp3", "ultra", "session"), ("mali-g72mp3", "low", "cold"),  # T, C
    ("adreno-530", "ultra", "session"), ("adreno-530", "high", "cold"),  # M, T
    ("adreno-530", "very-low", "cold"),  # at the cap
    ("adreno-642l", "ultra", "session"), ("adreno-642l", "medium", "cold"),  # M, C
    ("adreno-740", "ultra", "session"), ("adreno-740", "low", "cold"),  # M, at the cap
    ("adreno-740", "medium", "cold"),  # at the cap
)
FITTED = tuple(dict.fromkeys(pid for pid, _, _ in PLAN))
HELD_OUT = ("adreno-630", "mali-g76mp10", "powervr-gx6450", "mali-t760mp8")
NOISE = 0.04  # log-normal per-figure measurement noise
NOISE_SEEDS = (0, 1, 2, 3)
MINUTES = 10.0
CAP = 60.0


def _sessions(workload, pids: tuple[str, ...], tiers: tuple[int, ...], minutes: float,
              seed: int) -> list[tuple[float, float, float]]:
    """(cold, session average, second-half average) FPS of each GPU's tier played uncapped."""
    devices = [device_model.build(get_profile(p), workload, params()) for p in pids]
    govs = [REGISTRY["fixed"](GovernorContext(
        tier_names=tuple(t.name for t in workload.tiers),
        quality=tuple(t.quality for t in workload.tiers),
        nominal_cost=(1.0,) * len(workload.tiers), refresh_hz=d.refresh_hz, tier=tier))
        for d, tier in zip(devices, tiers, strict=True)]
    out = []
    for run in run_batch(devices, govs, minutes, seed):
        fps = run.timeline.fps
        out.append((float(fps[:5].mean()), float(fps.mean()), float(fps[len(fps) // 2:].mean())))
    return out


def _synthetic_csv(path: Path, truth, seed: int) -> Path:
    """The PLAN's figures of `truth` with log-normal noise of seed `seed`, capped at CAP."""
    names = [t.name for t in truth.tiers]
    played = _sessions(truth, tuple(pid for pid, _, _ in PLAN),
                       tuple(names.index(t) for _, t, _ in PLAN), MINUTES, seed=1)
    rng = np.random.default_rng(seed)
    lines = []
    for (pid, tier, kind), (cold, avg, late) in zip(PLAN, played, strict=True):
        noisy = [min(v * float(np.exp(rng.normal(0.0, NOISE))), CAP) for v in (cold, avg, late)]
        if kind == "session":
            lines.append({"gpu": pid, "tier": tier, "avg_fps": f"{noisy[1]:.2f}",
                          "sustained_fps": f"{noisy[2]:.2f}", "minutes": MINUTES, "fps_cap": CAP})
        else:
            lines.append({"gpu": pid, "tier": tier, "avg_fps": f"{noisy[0]:.2f}",
                          "sustained_fps": "", "minutes": "", "fps_cap": CAP})
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(lines[0]))
        w.writeheader()
        w.writerows(lines)
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """The PLAN's measurements of the arena scaled by TRUE, one fit per noise seed."""
    base = game_workload()
    truth = scaled_workload(base, TRUE, "truth", "synthetic", "arena x known factors")
    tmp = tmp_path_factory.mktemp("fit")
    fits = {}
    for seed in NOISE_SEEDS:
        ms = read_measurements(_synthetic_csv(tmp / f"synthetic-{seed}.csv", truth, seed), base)
        fits[seed] = (ms, fit_rows(ms.rows, base, params(), seed=0, bootstrap=0))
    return {"base": base, "truth": truth, "fits": fits}


def test_synthetic_design_binds_every_factor(synthetic: dict) -> None:
    """The design does what it claims: at the truth (and at every seed's fit) each factor binds at
    least 3 uncensored rows, some rows are censored, and the cold starts at the cap are."""
    base, truth = synthetic["base"], synthetic["truth"]
    for ms, res in synthetic["fits"].values():
        rows = ms.rows
        assert len(rows) == len(PLAN) + sum(k == "session" for _, _, k in PLAN)
        assert sum(m.censored for m in rows) >= 3
        d = design(rows, base, params())
        at_truth = d.binding_rows(TRUE.log(), res.weights)[[not m.censored for m in rows]]
        assert (at_truth.sum(axis=0) >= 3).all(), at_truth.sum(axis=0)
        assert (res.solution.binds >= 3).all(), res.solution.binds
    assert truth.name == "truth"


def test_synthetic_factors_recovered(synthetic: dict) -> None:
    """Every factor within 15 % of the truth at every noise seed (4 % noise per figure on 26
    figures; measured over seeds 0-7: at most 7.1 %, ALU), identified by the data, not the priors.
    A fit held by the shape prior would pull ALU up and DRAM down toward their geometric mean
    (x8.8); a search that never leaves the base's CPU (x1, before the CPU grid) came out at x1.0
    against the true x3."""
    for seed, (_, res) in synthetic["fits"].items():
        f = res.factors
        for k in ("alu", "tex", "mem", "cpu"):
            got, want = getattr(f, k), getattr(TRUE, k)
            assert abs(np.log(got / want)) < np.log(1.15), (seed, k, got, want)
        assert res.solution.identified.all(), (seed, res.solution.posterior_sd, res.solution.binds)


def test_synthetic_fit_predicts_held_out_gpus(synthetic: dict, tmp_path: Path) -> None:
    """The fitted file, costed by the simulator as any workload, predicts 4 GPUs it never saw
    within 10 % (cold and settled ten-minute averages at the top tier), and leave-one-GPU-out is
    within 10 % on median, at every noise seed, and beats the constant predictor."""
    base = synthetic["base"]
    top = (len(base.tiers) - 1,) * len(HELD_OUT)
    wants = _sessions(synthetic["truth"], HELD_OUT, top, MINUTES, seed=3)
    for seed, (ms, res) in synthetic["fits"].items():
        out = tmp_path / f"fitted-{seed}.toml"
        write_workload(scaled_workload(base, res.factors, "fitted", "synthetic", "fit"), out)
        gots = _sessions(load_workload(out), HELD_OUT, top, MINUTES, seed=3)
        for pid, want, got in zip(HELD_OUT, wants, gots, strict=True):
            for w, g in zip(want, got, strict=True):
                assert abs(g / w - 1.0) < 0.10, (seed, pid, want, got)
        loo = _median_abs(res.loo_fps, ms.rows)
        assert loo < 0.10, (seed, loo)
        assert loo < _median_abs(res.baseline_loo_fps, ms.rows)


def test_fit_reproduced_by_the_simulator(synthetic: dict, tmp_path: Path) -> None:
    """The fit's own cold-start prediction equals the simulator's cost of the written file."""
    res, base = synthetic["fits"][NOISE_SEEDS[0]][1], synthetic["base"]
    out = tmp_path / "fitted.toml"
    write_workload(scaled_workload(base, res.factors, "fitted", "synthetic", "fit"), out)
    fitted = load_workload(out)
    d = design(res.rows, base, params())
    cold = d.predict(res.solution.x, peak_weights(d))
    for m, fps in zip(res.rows, cold, strict=True):
        dm = device_model.build(m.profile, fitted, params())
        # the simulator's uncapped FPS at the top DVFS step: the slower of GPU and CPU
        uncapped = 1000.0 / max(dm.gpu_ms[m.tier, -1], dm.cpu_ms[m.tier])
        want = min(uncapped, m.cap or np.inf)
        assert fps == pytest.approx(want, rel=1e-9)


def test_censored_rows_are_bounds(tmp_path: Path) -> None:
    """Rows at the cap say 'at least the cap': refitting with every capped phone's figure raised
    to exactly the cap (still censored) leaves the factors where they were, whereas the same
    figures as values would pull the game lighter."""
    base = game_workload()
    rows = [("adreno-330", 20.0, ""), ("mali-t760mp8", 30.0, ""), ("adreno-530", 45.0, ""),
            ("mali-g52mp1", 18.0, ""), ("apple-a13", 59.5, "60"), ("adreno-740", 59.6, "60")]

    def fit(rs: list[tuple[str, float, str]]) -> Factors:
        p = tmp_path / "m.csv"
        p.write_text("gpu,avg_fps,fps_cap\n" + "".join(f"{g},{v},{c}\n" for g, v, c in rs))
        return fit_rows(read_measurements(p, base).rows, base, params(), bootstrap=0).factors

    a = fit(rows)
    b = fit([(g, 60.0 if c else v, c) for g, v, c in rows])
    assert a.log() == pytest.approx(b.log(), abs=1e-3)
    # the capped phones' figures as values three times higher, under a cap they do not reach (no
    # cap at all would put 180 FPS over the profiles' 60 Hz displays: an error)
    uncapped = fit([(g, v * (3.0 if c else 1.0), "240") for g, v, c in rows])
    assert not np.allclose(uncapped.log(), a.log(), atol=0.05)


# -- the real game --------------------------------------------------------------------------
GAME_TABLE = SHARED / "data" / "game_fps.csv"


@pytest.fixture(scope="module")
def genshin() -> dict[str, object]:
    base = game_workload()
    ms = read_measurements(GAME_TABLE, base, game="Genshin Impact",
                           setting="Highest graphics settings")
    return {"ms": ms, "res": fit_rows(ms.rows, base, params(), bootstrap=0)}


def test_genshin_rows_and_unprofiled_gpus(genshin: dict) -> None:
    ms = genshin["ms"]
    assert len(ms.rows) >= 16 and len(ms.gpus) >= 9
    # the table's GPUs without a profile are reported, not fitted on a neighbour: only the iPads'
    # Apple M1/M2 since the mass-market profiles (issue 12)
    assert {s.gpu for s in ms.skipped} == {"Apple M1 GPU (8-core)", "Apple M2 GPU (10-core)"}
    assert all(m.profile.id != "generic-gles3-low" for m in ms.rows)
    # the three GPUs profiled since are fitted on their own profiles, none of them calibrated on
    # results of its own (the report says so per row)
    basis = {m.gpu: (m.profile.id, m.profile_basis) for m in ms.rows}
    assert basis["Mali-G710 MC10"] == ("mali-g710-mc10", "specs")
    assert basis["Adreno 660"] == ("adreno-660", "specs")
    assert basis["Mali-G78 MP14"] == ("mali-g78mp14", "anchored")
    assert basis["Adreno 740"] == ("adreno-740", "benchmarks")
    assert sum(m.censored for m in ms.rows) >= 3


def _median_abs(preds: np.ndarray, rows: list) -> float:
    return float(np.median([abs(p / m.fps - 1) for p, m in zip(preds, rows, strict=True)
                            if not m.censored]))


def _caveated_lines() -> set[int]:
    """Lines of the Genshin rows whose own source text puts a caveat on them: the 2021 tests ("older
    game version/protocol than the 2022-23 charts") and the figure two relays attribute to
    different devices ("possible mix-up")."""
    with GAME_TABLE.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        return {reader.line_num for r in reader if r["game"] == "Genshin Impact"
                and ("(2021 test)" in r["setting"] or "mix-up" in r["note"])}


def test_genshin_leave_one_gpu_out(genshin: dict) -> None:
    """The published Genshin figures (Golden Reviewer's protocol, highest settings, 60 FPS cap), 14
    uncensored rows on 9 GPUs, fitted by the four-factor model with every row costed at its SoC
    (`device_profiles.socs`). Measured: median |error| 12.9 % fitted, 25.0 % leave-one-GPU-out,
    against the constant predictor's 11.7 %; on the 11 rows the table puts no caveat on, 6.3 %
    fitted and 22.0 % left out against the constant's 7.5 %. Before the SoC level (one CPU for
    every flagship, the A15 and G78 at their profiles' clocks) it was 6.8 / 17.7 % and 4.3 / 4.9 %:
    the four factors are each pinned by one GPU, and a few per cent on one GPU's rates moves the
    refits without it. The bounds hold what is measured, with room for the noise of a re-run; the
    model selection (next test) is what the command writes."""
    res = genshin["res"]
    assert _median_abs(res.fitted_fps, res.rows) < 0.15
    loo = _median_abs(res.loo_fps, res.rows)
    assert loo < 0.30
    # the game is several times the arena's cost on every binding limit of these GPUs
    assert res.factors.mem > 3.0
    # On all 14 the four factors do NOT beat the constant predictor: the report must say so
    # rather than claim skill
    baseline = _median_abs(res.baseline_loo_fps, res.rows)
    assert loo > baseline
    assert report.skill(report.summary(res.loo_fps, res.rows),
                        report.summary(res.baseline_loo_fps, res.rows))["beats_constant_baseline"] \
        is False

    caveated = _caveated_lines()
    assert len(caveated) == 3
    rows = [m for m in genshin["ms"].rows if m.line not in caveated]
    clean = fit_rows(rows, game_workload(), params(), bootstrap=0)
    assert len({m.profile.id for m in rows}) == 6
    assert _median_abs(clean.fitted_fps, rows) < 0.08
    # and left out it no longer beats the constant there either (22.0 against 7.5 %)
    assert _median_abs(clean.loo_fps, rows) > _median_abs(clean.baseline_loo_fps, rows)


def test_genshin_model_selection_against_every_baseline(genshin: dict) -> None:
    """The command's choice on the same rows. Of the fitted models the benchmark-ratio model in
    workload form with a fitted frame limit (the flagships average 55-59 under the 60 cap) is the
    best (12.5 % left out; without the limit 13.2 %, the four factors 25.0 %); the geometric mean
    over the other phones scaled by the reference-benchmark ratio is 6.6 %. The guesses being
    candidates, that guess is chosen: the chosen model is never worse than the best baseline on
    the rows it is chosen on, and it beats no baseline (it ties its own). The ranking says so, in
    order; the written form is the benchmark ladder at one level, near the guess on the rows."""
    from simulator.fit.job import select

    ms = genshin["ms"]
    sel = select(ms.rows, game_workload(), params(), bootstrap=0)
    assert sel.chosen == "guess-mean-ratio", sel.reason
    fitted = {k: v for k, v in sel.scores.items() if not k.startswith("guess-")}
    assert min(fitted, key=lambda k: fitted[k]) == "benchmark+limit"
    assert sel.fits["benchmark+limit"].limit_fps is not None
    assert 50.0 < float(sel.fits["benchmark+limit"].limit_fps) < 60.0
    assert sel.scores["benchmark+limit"] < sel.scores["benchmark"] < sel.scores["full"]
    assert sel.scores[sel.chosen] == pytest.approx(
        100 * _median_abs(sel.fit.loo_fps, ms.rows), abs=1e-9)
    assert sel.scores[sel.chosen] <= min(sel.baseline_scores.values())
    # each guess as a candidate predicts, left one GPU out, exactly as its baseline
    for k, b in (("guess-constant", "constant"), ("guess-mean-ratio", "mean_ratio"),
                 ("guess-nearest-ratio", "nearest_ratio")):
        np.testing.assert_array_equal(sel.fits[k].loo_fps, sel.baselines[b])
    vs = report.versus_baselines(sel)
    assert vs["beats_every_baseline"] is False and vs["best_baseline"] == "mean_ratio"
    assert vs["chosen_is_guess"] == "mean_ratio"
    ranked = report.ranking(sel)
    meds = [e["median_abs_pct"] for e in ranked]
    assert meds == sorted(meds) and ranked[0]["name"] == "guess-mean-ratio"
    assert ranked[0]["chosen"] and ranked[1]["name"] == "mean_ratio"
    # the written form plays the guess's own predictions of the rows: within 15 % on every row
    f = sel.fit
    assert f.guess_fps is not None and not f.solution.identified.any()
    assert np.max(np.abs(f.fitted_fps / f.guess_fps - 1.0)) < 0.15


def test_constant_baseline_is_left_one_gpu_out() -> None:
    """Each GPU's rows at min(their cap, the median of the other GPUs' figures), by hand."""
    base = game_workload()

    def row(line: int, pid: str, fps: float, cap: float | None) -> Measurement:
        return Measurement(line, pid, get_profile(pid), "benchmarks", "", (1920, 1080), "given",
                           4, "ultra", "peak", fps, cap, None, False)

    rows = [row(2, "adreno-530", 30.0, None), row(3, "adreno-530", 34.0, None),
            row(4, "adreno-740", 50.0, 45.0), row(5, "mali-g52mp1", 10.0, None)]
    got = constant_loo(rows)
    # 530: median(50, 10) = 30; 740: median(30, 34, 10) = 30 (under its cap 45); G52: median(30,
    # 34, 50) = 34
    assert got == pytest.approx([30.0, 30.0, 30.0, 34.0])
    assert len(base.tiers) == 5


def test_genshin_bootstrap_resamples_gpus(genshin: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """The bootstrap draws GPUs, each with all its rows (their figures share the profile's error),
    so its intervals are as wide as one GPU's pull: the texture factor, which the Adreno 730's
    sustained rows alone pin (x6.2 without them), spans more than x1.5 where a bootstrap over rows
    gave [17.0, 19.0]; a factor the data do not identify gets no interval at all (not the
    zero-width [1.00, 1.00] the CPU factor had)."""
    ms, base = genshin["ms"], game_workload()
    seen: list[np.ndarray] = []
    real = solve.solve

    def spy(*args, **kw):  # type: ignore[no-untyped-def]
        counts = args[4] if len(args) > 4 else kw.get("counts")
        if counts is not None:
            seen.append(np.asarray(counts))
        return real(*args, **kw)

    monkeypatch.setattr(solve, "solve", spy)
    res = fit_rows(ms.rows, base, params(), bootstrap=30)
    monkeypatch.undo()
    boot = seen[-30:]
    gpu = np.array([m.profile.id for m in ms.rows])
    for counts in boot:
        for g in set(gpu):
            assert len(set(counts[gpu == g])) == 1  # a GPU's rows drawn together
    assert any(len(set(c)) > 2 for c in boot)  # some GPUs drawn twice or more, some not at all
    iv = res.interval()
    assert set(iv) == {k for k, ok in zip(FACTORS, res.solution.identified, strict=True) if ok}
    assert "cpu" not in iv and "tex" in iv
    assert iv["tex"][1] / iv["tex"][0] > 1.5, iv


def test_bootstrap_tiers_reproduce_the_fleet_prediction(genshin: dict) -> None:
    """The fast path the bootstrap's tier stability uses (the fitted game's settled clocks reused,
    `fleet.bootstrap_tiers`) gives every profile the tier `tier_rule.choose_tiers` simulates for it, at
    the fitted factors, and the tier shares' interval brackets the fitted shares."""
    from simulator.fit.fleet import (
        bootstrap_tiers,
        tier_share,
        tier_share_interval,
        tier_stability,
    )
    from simulator.fit.gpu import fleet_profiles
    from simulator.tier_rule import choose_tiers

    res, base = genshin["res"], game_workload()
    w = scaled_workload(base, res.factors, "g", "g", "g")
    preds = choose_tiers(w, fleet_profiles(), params())
    tiers = bootstrap_tiers(base, preds, res.solution.x[None, :], params())
    assert tiers[0].tolist() == [p.tier for p in preds]
    assert (tier_stability(preds, tiers) == 1.0).all()
    lighter = bootstrap_tiers(base, preds, (res.solution.x - np.log(3.0) * np.array(
        [1, 1, 1, 0]))[None, :], params())
    assert (lighter[0] >= tiers[0]).all() and (lighter[0] > tiers[0]).any()
    iv = tier_share_interval(w, np.concatenate([tiers, lighter]), lo=0.0, hi=100.0)
    for name, share in tier_share(w, preds).items():
        assert iv[name][0] <= share <= iv[name][1]


def test_presets_of_the_setting_text() -> None:
    """The table's setting words map to the base's tiers; a text naming none, or two, has none."""
    base = game_workload()
    names = [t.name for t in base.tiers]
    cases = {
        "Smooth graphics + Extreme (60) fps, anti-aliasing off, 30 min": "very-low",
        "recommended Medium graphics (game default); 15 min": "medium",
        "Highest graphics settings, 60 fps limit (Golden Reviewer test protocol)": "ultra",
        "image quality max, 60 fps unlocked; GameBench 33m31s": "ultra",
        "NanoReview label [Low]": "low",
        "60 fps mode (config caps quality at High in 60 fps mode)": "high",
    }
    for text, want in cases.items():
        tier, why = preset_tier(text, base)
        assert tier is not None and names[tier] == want, (text, why)
    for text in ("setting not stated; GameBench", "game-locked 30 fps setting; 15 min",
                 "PUBG default settings (unmodified install)", "Low and High presets compared"):
        assert preset_tier(text, base)[0] is None, text


def test_table_rows_without_a_preset_are_skipped_not_top_tier() -> None:
    """PUBG Mobile's rows: 'Smooth graphics' is played at the lowest tier, 'recommended Medium' at
    medium, and a row whose text names no preset is skipped and listed (before: every one of them
    played at the top tier); `--tier` says what such rows played."""
    base = game_workload()
    ms = read_measurements(GAME_TABLE, base, game="PUBG Mobile")
    by_line = {m.line: m.tier_name for m in ms.rows}
    with GAME_TABLE.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        text = {}
        for r in reader:
            if r["game"] == "PUBG Mobile":
                text[reader.line_num] = r["setting"]
    smooth = [n for n, t in text.items() if t.startswith("Smooth graphics")]
    medium = [n for n, t in text.items() if "recommended Medium" in t]
    assert smooth and all(by_line[n] == "very-low" for n in smooth)
    assert medium and all(by_line[n] == "medium" for n in medium)
    unnamed = {s.line for s in ms.skipped if "no graphics preset" in s.reason}
    assert {n for n, t in text.items() if "not stated" in t} <= unnamed
    assert not unnamed & set(by_line)
    with_tier = read_measurements(GAME_TABLE, base, game="PUBG Mobile", tier="high")
    assert {m.line: m.tier_name for m in with_tier.rows if m.line in unnamed} == \
        dict.fromkeys(unnamed & {m.line for m in with_tier.rows}, "high")
    assert by_line == {m.line: m.tier_name for m in with_tier.rows if m.line not in unnamed}


# the shared table's other games with enough uncensored lines on profiled GPUs to fit
OTHER_GAMES = ("PUBG Mobile", "Call of Duty: Mobile", "Fortnite", "World of Tanks Blitz",
               "Shadowgun Legends")


@pytest.mark.parametrize("game", OTHER_GAMES)
def test_other_games_fit_and_face_the_constant_baseline(game: str, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """Every other game with enough rows fits from the command, its leave-one-GPU-out error is
    finite and reported beside the constant predictor's, the verdict matches the two, and a fit
    that does not beat it or misses its own rows by over 20 % says so in its warnings (README:
    only Call of Duty beats the constant)."""
    out = tmp_path / "g.toml"
    rc, text, err = _main(capsys, "workload", "fit", "--measurements", str(GAME_TABLE), "--game",
                          game, "--out", str(out), "--bootstrap", "0", "--json")
    assert rc == 0, err
    rep = json.loads(text)
    e = rep["error"]
    loo, base = e["leave_one_gpu_out"], e["constant_baseline_leave_one_gpu_out"]
    assert loo["rows"] == base["rows"] >= 4
    assert all(np.isfinite(r["loo_fps"]) and r["loo_fps"] > 0 for r in rep["rows"])
    want = [abs(r["baseline_loo_error_pct"]) for r in rep["rows"] if not r["censored"]]
    assert base["median_abs_pct"] == pytest.approx(float(np.median(want)), abs=0.01)
    beats = loo["median_abs_pct"] < base["median_abs_pct"]
    assert e["skill"]["beats_constant_baseline"] is beats
    assert any("constant predictor" in w for w in rep["warnings"]) is not beats
    big = e["fitted"]["median_abs_pct"] > report.WARN_FITTED_MEDIAN_PCT
    assert any("misses its own rows" in w for w in rep["warnings"]) is big
    assert ("constant predictor" in err) is not beats  # the warnings reach stderr under --json


# -- the command ----------------------------------------------------------------------------
GOOD = ("gpu,device,tier,avg_fps,sustained_fps,minutes,fps_cap\n"
        "adreno-330,,ultra,9.5,,,\n"
        "Adreno (TM) 530,,ultra,31,28,10,60\n"
        "mali-t760mp8,,ultra,20.5,,,\n"
        "apple-a13,,ultra,59.6,,,60\n"
        "mali-g52mp1,,high,14,,,\n")


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from fidelity.cli import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize(
    ("csv_text", "extra", "needle"),
    [
        (GOOD.replace("adreno-330", "adreno-33O"), (), "unknown GPU 'adreno-33O'"),
        (GOOD.replace("mali-g52mp1,,high", "mali-g52mp1,,hgih"), (), "unknown tier 'hgih'"),
        (GOOD.replace(",9.5,", ",0,"), (), "must be a positive number"),
        (GOOD.replace(",20.5,", ",-4,"), (), "must be a positive number"),
        (GOOD.replace(",20.5,", ",fast,"), (), "is not a number"),
        ("gpu,tier,avg_fps\nadreno-330,ultra,9\nadreno-530,ultra,30\nmali-t760mp8,ultra,20\n", (),
         "3 line(s) with a figure below the cap on 3 GPU(s)"),
        # 4 figures, but 2 lines: a line's average and sustained figures are one session
        ("gpu,tier,avg_fps,sustained_fps,minutes\nadreno-330,ultra,9,8,10\nadreno-530,ultra,30,25,10\n",
         (), "2 line(s) with a figure below the cap on 2 GPU(s)"),
        # 4 lines, every one at the cap: bounds only
        ("gpu,tier,avg_fps,fps_cap\nadreno-740,ultra,59.5,60\napple-a13,ultra,59.6,60\n"
         "adreno-730,ultra,59.8,60\napple-a16,ultra,59.9,60\n", (), "4 line(s) only at the cap"),
        # 4 lines on one GPU
        ("gpu,tier,avg_fps\nadreno-330,ultra,9\nadreno-330,ultra,9.2\nadreno-330,ultra,8.9\n"
         "adreno-330,ultra,9.1\n", (), "4 line(s) with a figure below the cap on 1 GPU(s)"),
        # a device the profile does not list, where it would set the resolution
        (GOOD.replace("adreno-330,,", "adreno-330,Nonexistent Phone 9000,"), (),
         "device 'Nonexistent Phone 9000' is not one of the adreno-330 profile's devices"),
        # over the display's refresh with no cap
        (GOOD.replace(",9.5,", ",9000,"), (), "9000 FPS with no fps_cap is over"),
        ("gpu,tier,avg_fps\nadreno-330,ultra,9\n", ("--tier", "best"), "unknown tier 'best'"),
        ("tier,avg_fps\nmax,3\n", (), "a 'gpu' column"),
        ("device,avg_fps\nx,3\n", (), "no gpu (and no device or soc that names a profiled GPU)"),
        (GOOD, ("--game", "Genshin Impact"), "shared game table"),
        (GOOD.replace("59.6,,,60", "75,,,60"), (), "over the frame cap"),
    ],
)
def test_fit_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          csv_text: str, extra: tuple[str, ...], needle: str) -> None:
    m = tmp_path / "m.csv"
    m.write_text(csv_text)
    out = tmp_path / "game.toml"
    rc, stdout, err = _main(capsys, "workload", "fit", "--measurements", str(m), "--out", str(out),
                            "--bootstrap", "0", *extra)
    assert rc == 2, (stdout, err)
    assert needle in err
    assert err.startswith("fidelity workload: error:") and err.count("\n") == 1
    assert not out.exists()  # nothing written on bad input


def test_fit_bad_paths(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = tmp_path / "m.csv"
    m.write_text(GOOD)
    for args, needle in ((("--measurements", str(tmp_path / "none.csv"), "--out", "g.toml"),
                          "no such file"),
                         (("--measurements", str(m), "--out", str(tmp_path / "g.json")),
                          "expected a .toml"),
                         (("--measurements", str(m), "--out", str(tmp_path / "no" / "g.toml")),
                          "does not exist")):
        rc, _, err = _main(capsys, "workload", "fit", *args)
        assert rc == 2 and needle in err and err.count("\n") == 1


def test_genshin_table_game_must_exist(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = _main(capsys, "workload", "fit", "--measurements", str(GAME_TABLE), "--out",
                       str(tmp_path / "g.toml"), "--game", "Genshin")
    assert rc == 2 and "did you mean 'Genshin Impact'" in err


def test_fitted_file_is_an_ordinary_workload(tmp_path: Path) -> None:
    """fit -> the file every entry point takes: fleet, simulate, predict, settings seed."""
    import subprocess
    import sys

    fidelity = str(Path(sys.executable).with_name("fidelity"))

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([fidelity, *args], capture_output=True, text=True, timeout=300)

    m = tmp_path / "m.csv"
    m.write_text(GOOD)
    game = tmp_path / "my_game.toml"
    png = tmp_path / "fit.png"
    r = run("workload", "fit", "--measurements", str(m), "--out", str(game), "--bootstrap", "5",
            "--plot", str(png), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert len(rep["rows"]) == 6 and {"fitted_fps", "loo_fps", "loo_error_pct"} <= set(rep["rows"][0])
    assert set(rep["factors"]) == {"alu", "tex", "mem", "cpu"}
    for f in rep["factors"].values():  # an interval for the identified factors only
        assert (f["interval_68"] is None) is (not f["identified"])
        assert f["interval_68"] is None or f["interval_68"][0] <= f["interval_68"][1]
    assert rep["error"]["skill"]["beats_constant_baseline"] in (True, False)
    chosen = rep["model_selection"]["chosen"]
    if rep["model_selection"]["models"][chosen]["guess"] is None:
        assert all(0.0 <= x["tier_stability"] <= 1.0 for x in rep["fleet"])
        assert set(rep["tier_share_interval_68"]) == set(rep["tier_share"])
    else:  # a guess chosen: nothing in it is fitted to the figures, so it has no bootstrap
        assert all(x["tier_stability"] is None for x in rep["fleet"])
        assert rep["tier_share_interval_68"] is None
    assert abs(sum(rep["tier_share"].values()) - 1.0) <= 5 * 0.5e-4  # 5 shares rounded to 1e-4
    # by players: the default fleet's weights over the profiles' tiers
    from simulator.fleet import load_fleet

    shares = load_fleet("default").shares()
    want = dict.fromkeys(rep["tier_share_players"], 0.0)
    for x in rep["fleet"]:
        want[x["tier"]] += shares.get(x["profile"], 0.0)
    assert rep["tier_share_players"] == pytest.approx(
        {t: v / sum(want.values()) for t, v in want.items()}, abs=1e-4)
    assert rep["player_weights"]["proxy"] is True
    basis = rep["error"]["leave_one_gpu_out_by_profile_basis"]
    assert {r["profile_basis"] for r in rep["rows"]} == set(basis)
    assert sum(b["rows"] for b in basis.values()) == rep["error"]["leave_one_gpu_out"]["rows"]
    assert len(rep["fleet"]) >= 40 and {"tier", "target_fps", "settled_fps"} <= set(rep["fleet"][0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    w = load_workload(game)
    assert w.name == "my_game" and "fidelity workload fit" in w.provenance
    assert w.tiers[-1].passes[0].bytes != game_workload().tiers[-1].passes[0].bytes

    r = run("fleet", "--workload", str(game), "--devices", "adreno-530,mali-g52mp1", "--minutes",
            "3", "--json")
    assert r.returncode == 0, r.stderr
    assert {x["device"] for x in json.loads(r.stdout)} == {"adreno-530", "mali-g52mp1"}
    r = run("simulate", "--device", "adreno-530", "--workload", str(game), "--minutes", "3",
            "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["chosen_tier"] in [t.name for t in w.tiers]
    r = run("predict", "--device", "adreno-530", "--workload", str(game), "--json")
    assert r.returncode == 0, r.stderr
    pred = json.loads(r.stdout)
    row = next(x for x in rep["fleet"] if x["profile"] == "adreno-530")
    assert pred["tier"] == row["tier"] and pred["settled_fps"] == row["settled_fps"]
    db = f"sqlite:///{tmp_path / 'seed.sqlite3'}"
    r = run("settings", "seed", "--database-url", db, "--workload", str(game))
    assert r.returncode == 0, r.stderr
    assert "seeded" in r.stdout
    import sqlalchemy as sa

    from simulator.workload import workload_label

    with sa.create_engine(db).connect() as c:
        reasons = [x[0] for x in c.execute(sa.text("SELECT reason FROM settings_changes"))]
    # the game by name and content hash, never by the path it was read from
    assert any(workload_label(w) in x for x in reasons) and not any(str(game) in x for x in reasons)


# -- the default game -----------------------------------------------------------------------
def test_default_game_is_the_anchored_arena() -> None:
    """The checked-in default game is the measured arena x the factor its provenance states (stale
    after a new arena export or a recalibration: `python -m simulator.fit.anchor`), and the anchor
    holds: the studio's reference phone settles at 25 FPS at the top tier, within
    ANCHOR_TOLERANCE_FPS (0.5 FPS), so the talk's rule gives it a 30 FPS target and a lower tier."""
    from simulator.fit import anchor
    from simulator.run import REFERENCE_GPU, RunConfig
    from simulator.tier_rule import choose_tiers
    from simulator.workload import DEFAULT_GAME

    assert DEFAULT_GAME == anchor.NAME and RunConfig().workload == DEFAULT_GAME
    w = game_workload(DEFAULT_GAME)
    s = anchor.stated_factor(w)
    assert 2.0 < s < 50.0 and "25 FPS" in w.provenance and REFERENCE_GPU in w.provenance
    want = anchor.rebuild(game_workload("arena"), REFERENCE_GPU, s)
    assert w.model_dump() == want.model_dump(), "stale: run `python -m simulator.fit.anchor`"
    pred = choose_tiers(w, [get_profile(REFERENCE_GPU)], params())[0]
    assert pred.settled_fps[-1] == pytest.approx(anchor.ANCHOR_FPS, abs=anchor.ANCHOR_TOLERANCE_FPS)
    assert pred.target_fps == 30 and pred.tier < len(w.tiers) - 1
    assert pred.settled_fps[pred.tier] >= 39.0  # "needs a setting that holds 40"


def test_genshin_command_writes_a_workload_fleet_runs(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's 'done when': the command on the shared table's Genshin rows prints per-row
    measured vs predicted, leave-one-GPU-out error and per-profile tiers, and `fleet --workload`
    runs what it wrote."""
    out = tmp_path / "genshin.toml"
    rc, text, err = _main(capsys, "workload", "fit", "--measurements", str(GAME_TABLE), "--game",
                          "Genshin Impact", "--setting", "Highest graphics settings", "--out",
                          str(out), "--bootstrap", "0")
    assert rc == 0, err
    assert "leave-one-GPU-out  median |error|" in text and "Motorola Edge X30" in text
    assert "skipped 2 rows" in text and "Apple M1 GPU (8-core)" in text
    assert "by profile basis:" in text and "by players" in text
    assert "adreno-530" in text and "fleet on each tier" in text
    rc, text, err = _main(capsys, "fleet", "--workload", str(out), "--devices",
                          "adreno-740,mali-g52mp1", "--minutes", "2", "--json")
    assert rc == 0, err
    assert {r["device"] for r in json.loads(text)} == {"adreno-740", "mali-g52mp1"}
