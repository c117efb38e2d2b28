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
from simulator import device_model
from simulator.engine import run_batch
from simulator.fit.job import fit_rows
from simulator.fit.measurements import read_measurements
from simulator.fit.model import Factors, design, peak_weights, scaled_workload
from simulator.governors import REGISTRY, GovernorContext
from simulator.run import params
from simulator.workload import game_workload

from .conftest import SHARED

TRUE = Factors(alu=3.0, tex=4.0, mem=3.5, cpu=1.4)
# GPUs of every balance: ALU-bound old parts, texture-bound Malis, DRAM-bound flagships
FITTED = ("adreno-330", "mali-g52mp1", "powervr-ge8320", "mali-t760mp8", "adreno-530",
          "adreno-640", "apple-a13", "adreno-740")
HELD_OUT = ("adreno-630", "mali-g76mp10", "powervr-gx6450", "mali-g72mp12")
NOISE = 0.04  # log-normal per-row measurement noise
MINUTES = 10.0


def _sessions(workload, pids: tuple[str, ...], tier: int, minutes: float,
              seed: int) -> list[tuple[float, float, float]]:
    """(cold, session average, second-half average) FPS of `tier` played uncapped, per GPU."""
    devices = [device_model.build(get_profile(p), workload, params()) for p in pids]
    govs = [REGISTRY["fixed"](GovernorContext(
        tier_names=tuple(t.name for t in workload.tiers),
        quality=tuple(t.quality for t in workload.tiers),
        nominal_cost=(1.0,) * len(workload.tiers), refresh_hz=d.refresh_hz, tier=tier))
        for d in devices]
    out = []
    for run in run_batch(devices, govs, minutes, seed):
        fps = run.timeline.fps
        out.append((float(fps[:5].mean()), float(fps.mean()), float(fps[len(fps) // 2:].mean())))
    return out


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Measurements of the arena scaled by TRUE, simulated on FITTED with noise; the top tier is
    played under a 60 FPS cap, so the fast phones' rows are censored."""
    base = game_workload()
    truth = scaled_workload(base, TRUE, "truth", "synthetic", "arena x known factors")
    rng = np.random.default_rng(7)
    top = len(base.tiers) - 1
    lines = []
    for pid, (cold, avg, late) in zip(FITTED, _sessions(truth, FITTED, top, MINUTES, seed=1),
                                      strict=True):
        noisy = [v * float(np.exp(rng.normal(0.0, NOISE))) for v in (cold, avg, late)]
        capped = [min(v, 60.0) for v in noisy]
        lines.append({"gpu": pid, "tier": "ultra", "avg_fps": f"{capped[1]:.2f}",
                      "sustained_fps": f"{capped[2]:.2f}", "minutes": MINUTES, "fps_cap": 60})
    fast = ("adreno-740", "apple-a13")  # the lowest tier uncapped: CPU-bound on these
    for pid, (cold, _, _) in zip(fast, _sessions(truth, fast, 0, 1.0, seed=2), strict=True):
        lines.append({"gpu": pid, "tier": "very-low",
                      "avg_fps": f"{cold * float(np.exp(rng.normal(0.0, NOISE))):.2f}"})
    path = tmp_path_factory.mktemp("fit") / "synthetic.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["gpu", "tier", "avg_fps", "sustained_fps", "minutes",
                                           "fps_cap"])
        w.writeheader()
        w.writerows(lines)
    ms = read_measurements(path, base)
    res = fit_rows(ms.rows, base, params(), seed=0, bootstrap=10)
    return {"base": base, "truth": truth, "ms": ms, "res": res}


def test_synthetic_rows_include_censored_and_cpu_bound(synthetic: dict) -> None:
    rows = synthetic["ms"].rows
    assert len(rows) == 2 * len(FITTED) + 2
    assert sum(m.censored for m in rows) >= 3  # the fast phones hit the cap
    assert sum(not m.censored for m in rows) >= 8


def test_synthetic_factors_recovered(synthetic: dict) -> None:
    """Each factor within 12 % of the truth (about 3 sigma of the bootstrap on 18 rows with 4 %
    noise; one prior sd alone is x1.65). The truth is chosen so that every factor binds some of
    these GPUs: a factor that binds none is only bounded, and the fit says so (`identified`)."""
    res = synthetic["res"]
    f = res.factors
    for k in ("alu", "tex", "mem", "cpu"):
        got, want = getattr(f, k), getattr(TRUE, k)
        assert abs(np.log(got / want)) < np.log(1.12), (k, got, want)
    # the data, not the priors, set them
    assert res.solution.identified.all(), (res.solution.posterior_sd, res.solution.binds)


def test_synthetic_fit_predicts_held_out_gpus(synthetic: dict, tmp_path: Path) -> None:
    """The fitted file, costed by the simulator as any workload, predicts GPUs it never saw within
    8 % (cold and settled ten-minute averages), and leave-one-GPU-out is within 10 % on median."""
    res, base = synthetic["res"], synthetic["base"]
    out = tmp_path / "fitted.toml"
    write_workload(scaled_workload(base, res.factors, "fitted", "synthetic", "fit"), out)
    fitted = load_workload(out)
    top = len(base.tiers) - 1
    wants = _sessions(synthetic["truth"], HELD_OUT, top, MINUTES, seed=3)
    gots = _sessions(fitted, HELD_OUT, top, MINUTES, seed=3)
    for pid, want, got in zip(HELD_OUT, wants, gots, strict=True):
        for w, g in zip(want, got, strict=True):
            assert abs(g / w - 1.0) < 0.08, (pid, want, got)
    rows = res.rows
    errs = [abs(p / m.fps - 1.0) for p, m in zip(res.loo_fps, rows, strict=True) if not m.censored]
    assert np.median(errs) < 0.10, errs


def test_fit_reproduced_by_the_simulator(synthetic: dict, tmp_path: Path) -> None:
    """The fit's own cold-start prediction equals the simulator's cost of the written file."""
    res, base = synthetic["res"], synthetic["base"]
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
    uncapped = fit([(g, v * (3.0 if c else 1.0), "") for g, v, c in rows])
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
    uncensored rows on 9 GPUs. Measured (README): median |error| 6.8 % fitted, 17.7 % leave-one-GPU-
    out. The fitted bound stays 8 %. The leave-one-GPU-out bound is 25 %: three of the rows, the
    three GPUs profiled by issue 12 (Mali-G710 MC10 and Adreno 660 from their specs alone, Mali-G78
    MP14 anchored on one aggregator median), are mispredicted by 13-42 % even by a fit that sees
    them, and leaving the Adreno 740 or the A15 out leaves their pull to set the texture and DRAM
    factors (the 740 then 9-16 % short, the A15 +22 %). The median of the 14 falls between rows at
    13 % and 22 %; 25 % says half the rows are predicted within a quarter by a fit without their GPU.
    A heavy-tailed (Cauchy) loss and a per-GPU profile-error term were tried and do not help in
    general (README). The rows the table itself puts no caveat on are held to the old 8 %. The
    Snapdragon 8 Gen 1 rows are the outliers (a throttling chip that only its own rows reveal), so
    no bound is put on the maximum."""
    res = genshin["res"]
    assert _median_abs(res.fitted_fps, res.rows) < 0.08
    assert _median_abs(res.loo_fps, res.rows) < 0.25
    # the game is several times the arena's cost on every binding limit of these GPUs
    assert res.factors.mem > 3.0

    caveated = _caveated_lines()
    assert len(caveated) == 3
    rows = [m for m in genshin["ms"].rows if m.line not in caveated]
    clean = fit_rows(rows, game_workload(), params(), bootstrap=0)
    assert len({m.profile.id for m in rows}) == 6
    assert _median_abs(clean.fitted_fps, rows) < 0.08
    assert _median_abs(clean.loo_fps, rows) < 0.08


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
         "3 usable measurement(s) for 4 factors"),
        ("gpu,tier,avg_fps\nadreno-330,ultra,9\n", ("--tier", "best"), "unknown tier 'best'"),
        ("device,avg_fps\nx,3\n", (), "a 'gpu' column"),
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
    assert rep["factors"]["mem"]["interval_68"][0] <= rep["factors"]["mem"]["value"] * 1.0001
    assert abs(sum(rep["tier_share"].values()) - 1.0) < 1e-6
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
    r = run("settings", "seed", "--database-url", db, "--workload", str(game), "--minutes", "3")
    assert r.returncode == 0, r.stderr
    assert "seeded" in r.stdout
    import sqlalchemy as sa

    with sa.create_engine(db).connect() as c:
        reasons = [x[0] for x in c.execute(sa.text("SELECT reason FROM settings_changes"))]
    assert any(str(game) in x for x in reasons)


# -- the default game -----------------------------------------------------------------------
def test_default_game_is_the_anchored_arena() -> None:
    """The checked-in default game is the measured arena x the factor its provenance states (stale
    after a new arena export or a recalibration: `python -m simulator.fit.anchor`), and the anchor
    holds: the studio's reference phone settles at 25 FPS at the top tier, within
    ANCHOR_TOLERANCE_FPS (0.5 FPS), so the talk's rule gives it a 30 FPS target and a lower tier."""
    from simulator.fit import anchor
    from simulator.fit.fleet import predict_fleet
    from simulator.run import REFERENCE_GPU, RunConfig
    from simulator.workload import DEFAULT_GAME

    assert DEFAULT_GAME == anchor.NAME and RunConfig().workload == DEFAULT_GAME
    w = game_workload(DEFAULT_GAME)
    s = anchor.stated_factor(w)
    assert 2.0 < s < 50.0 and "25 FPS" in w.provenance and REFERENCE_GPU in w.provenance
    want = anchor.rebuild(game_workload("arena"), REFERENCE_GPU, s)
    assert w.model_dump() == want.model_dump(), "stale: run `python -m simulator.fit.anchor`"
    pred = predict_fleet(w, [get_profile(REFERENCE_GPU)], params())[0]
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
