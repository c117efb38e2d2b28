"""The console script, run for real: help, JSON contracts, plots, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

FIDELITY = str(Path(sys.executable).with_name("fidelity"))


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([FIDELITY, *args], capture_output=True, text=True, timeout=300)


def test_help_lists_subcommands() -> None:
    r = run("--help")
    assert r.returncode == 0
    for sub in ("devices", "simulate", "fleet", "calibrate", "predict"):
        assert sub in r.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("simulate", "--device", "adreno-53O"), "close matches: adreno-530"),
        (("simulate", "--device", "nonsense-gpu"), "unknown device"),
        (("simulate", "--device", "adreno-530", "--governor", "tlak"), "close matches: talk"),
        (("simulate", "--device", "adreno-530", "--tier", "ultar"), "unknown tier"),
        (("simulate", "--device", "adreno-530", "--minutes", "-3"), "--minutes"),
        (("fleet", "--devices", "adreno-530,bogus"), "unknown device"),
        (("predict", "--device", "adreno-530", "--benchmark", "3dmark"), "invalid choice"),
        (("simulte",), "invalid choice"),
        (("simulate", "--device", "adreno-530", "--prior", "high"), "TIER:30"),
        (("simulate", "--device", "adreno-530", "--prior", "best:30"), "unknown tier"),
        (("simulate",), "required"),
    ],
)
def test_bad_input_is_a_usage_error_not_a_traceback(args: tuple[str, ...], needle: str) -> None:
    r = run(*args)
    assert r.returncode == 2
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert "usage" in r.stderr or "error" in r.stderr


def test_devices_match_json_contract() -> None:
    r = run("devices", "--match", "Adreno (TM) 530", "--json")
    assert r.returncode == 0
    assert json.loads(r.stdout) == {"input": "Adreno (TM) 530", "profile": "adreno-530", "match": "exact",
                                    "via": "renderer string", "supported": True,
                                    "configuration": "the model names its configuration"}
    bare = json.loads(run("devices", "--match", "Mali-G68", "--json").stdout)
    assert bare["match"] == "scaled" and bare["configuration"].startswith("Mali-G68 MC2 assumed")
    junk = json.loads(run("devices", "--match", "", "--json").stdout)
    assert junk["match"] == "default"
    gles2 = json.loads(run("devices", "--match", "Mali-400 MP", "--json").stdout)
    assert gles2["supported"] is False and "OpenGL ES 2.0" in gles2["reason"]
    two = json.loads(run("devices", "--match", "Mali-G71", "--match", "Mali-G71",
                         "--device-model", "Huawei Mate 9", "--json").stdout)
    assert [m["profile"] for m in two] == ["mali-g71mp8", "mali-g71mp8"]


def test_devices_lists_every_profile() -> None:
    r = run("devices", "--json")
    rows = json.loads(r.stdout)
    assert len(rows) >= 90
    assert {"id", "name", "fp32_gflops", "renderer_strings", "segment", "supported", "anchored"} <= set(rows[0])
    assert sum(1 for x in rows if x["segment"] != "high" and x["id"] != "generic-gles3-low") >= 35
    text = run("devices").stdout
    assert "anch" in text and "unsup" in text and "low/mid-range" in text


def test_predict_works_for_every_profile(capsys: pytest.CaptureFixture[str]) -> None:
    from fidelity.cli import main

    for p in __import__("device_profiles").load_profiles():
        if not p.supported:  # an ES 2.0-only GPU cannot run Manhattan 3.0 (ES 3.0): exit 2
            assert main(["predict", "--device", p.id, "--benchmark", "manhattan30", "--json"]) == 2
            capsys.readouterr()
            continue
        assert main(["predict", "--device", p.id, "--benchmark", "manhattan30", "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["device"] == p.id and out["predicted_fps"] > 0.5, p.id
    r = run("predict", "--device", "adreno-618", "--benchmark", "manhattan30", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["device"] == "adreno-618"


def test_fleet_weights_per_model_and_by_players(tmp_path: Path) -> None:
    r = run("fleet", "--weights", "default", "--minutes", "2", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["fleet"]["proxy"] is True and "device entries" in out["fleet"]["unit"]
    assert len(out["devices"]) >= 90
    assert sum(out["shares"].values()) == pytest.approx(1.0, abs=1e-3)
    s = out["summary"]
    for m in ("on_target_pct", "battery_drain_pct_per_h", "mean_quality"):
        assert set(s[m]) == {"per_model", "player_weighted"}
    # a player-weighted figure is not the per-model one: the weights matter
    assert s["battery_drain_pct_per_h"]["per_model"] != s["battery_drain_pct_per_h"]["player_weighted"]
    assert sum(v["models"] for v in s["tiers"].values()) == len(out["devices"])
    assert sum(v["players_pct"] for v in s["tiers"].values()) == pytest.approx(100, abs=0.5)
    text = run("fleet", "--weights", "default", "--devices", "adreno-306,adreno-530", "--minutes", "2")
    assert text.returncode == 0 and "by players" in text.stdout and "players%" in text.stdout
    bad = tmp_path / "fleet.toml"
    bad.write_text('name = "x"\nunit = "u"\nproxy = false\nprovenance = "p"\n'
                   '[[gpus]]\nprofile = "tegra-4"\nweight = 1\nbasis = "b"\n')
    for spec, needle in (("nope.toml", "no such fleet"), (str(bad), "cannot run the game")):
        r = run("fleet", "--weights", spec, "--minutes", "1")
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr


def test_predict_json_contract_accepts_renderer_strings() -> None:
    r = run("predict", "--device", "Adreno (TM) 630", "--benchmark", "manhattan31", "--json")
    out = json.loads(r.stdout)
    assert set(out) == {"device", "match", "via", "benchmark", "predicted_fps"}
    assert out["device"] == "adreno-630" and out["benchmark"] == "manhattan31"
    assert 20 < out["predicted_fps"] < 200


def test_predict_and_simulate_say_how_the_device_matched(capsys: pytest.CaptureFixture[str]) -> None:
    """A derived or neighbouring profile is never shown as the GPU itself: predict (text, --json,
    --workload) and simulate print the match kind and `via` of the one resolver."""
    from device_profiles import match
    from fidelity.cli import main

    scaled = match("Mali-G76 MC6")
    assert main(["predict", "--device", "Mali-G76 MC6", "--benchmark", "manhattan30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["device"], out["match"], out["via"]) == (scaled.profile_id, "scaled", scaled.via)
    assert "mali-g76mc4" in out["via"]
    assert main(["predict", "--device", "Adreno (TM) 725", "--benchmark", "manhattan30"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("adreno-620 manhattan30 offscreen 1080p: ")
    assert line.endswith(f"match: family ({match('Adreno (TM) 725').via})")
    assert main(["predict", "--device", "adreno-530", "--benchmark", "trex", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["match"] == "exact"
    assert main(["predict", "--device", "Adreno (TM) 725", "--workload", "arena", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["device"], out["match"]) == ("adreno-620", "family") and "725" in out["via"]
    r = run("simulate", "--device", "Mali-G76 MC6", "--minutes", "1", "--json")
    assert r.returncode == 0, r.stderr
    sim = json.loads(r.stdout)
    assert (sim["device"], sim["match"], sim["via"]) == (scaled.profile_id, "scaled", scaled.via)
    r = run("simulate", "--device", "Adreno (TM) 725", "--minutes", "1")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("device adreno-620 (match: family, nearest profiled model")


def test_simulate_json_has_the_documented_fields_and_writes_a_plot(tmp_path: Path) -> None:
    png = tmp_path / "run.png"
    r = run("simulate", "--device", "adreno-530", "--governor", "talk", "--minutes", "6",
            "--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("device", "governor", "seed", "stable_fps", "target_fps", "chosen_tier", "phases",
                "summary"):
        assert key in out
    for key in ("avg_fps", "p99_frame_ms", "jank_per_min", "on_target_pct", "avg_power_w",
                "battery_drain_pct_per_h", "max_temp_c", "quality", "quality_changes"):
        assert key in out["summary"]
    assert {p["name"] for p in out["phases"]} >= {"stabilize", "capped"}
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_fleet_table_and_json() -> None:
    r = run("fleet", "--devices", "adreno-330,adreno-740", "--minutes", "3")
    assert r.returncode == 0
    assert "adreno-330" in r.stdout and "on-target%" in r.stdout
    rows = json.loads(run("fleet", "--devices", "adreno-330,adreno-740", "--minutes", "3",
                          "--json").stdout)
    assert [x["device"] for x in rows] == ["adreno-330", "adreno-740"]


def test_same_seed_same_bytes_other_seed_other_numbers() -> None:
    args = ("simulate", "--device", "mali-g71mp8", "--minutes", "4", "--json")
    a = run(*args, "--seed", "7").stdout
    b = run(*args, "--seed", "7").stdout
    c = run(*args, "--seed", "8").stdout
    assert a == b
    assert json.loads(a)["summary"] != json.loads(c)["summary"]


def test_simulate_from_a_prior_skips_the_search(tmp_path: Path) -> None:
    from tests.workloads import write_heavier

    # a game heavy enough that this GPU needs less than the top tier (the measured arena runs ultra);
    # the prior is what a first session chose, as the server would hand it back
    heavy = write_heavier(tmp_path, 8.0)
    first = json.loads(run("simulate", "--device", "adreno-540", "--workload", heavy, "--json").stdout)
    tier, target = first["chosen_tier"], first["target_fps"]
    assert tier != "ultra"
    out = json.loads(run("simulate", "--device", "adreno-540", "--prior", f"{tier}:{target}", "--minutes",
                         "5", "--workload", heavy, "--json").stdout)
    assert [p["name"] for p in out["phases"]] == ["verify", "capped"]
    assert out["chosen_tier"] == tier and out["target_fps"] == target


def test_simulate_workload_errors_are_usage_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n")
    for value, needle in (("nope.toml", "no such workload"), (str(bad), "not a valid workload")):
        r = subprocess.run([sys.executable, "-m", "fidelity.cli", "simulate", "--device", "adreno-540",
                            "--workload", value], capture_output=True, text=True)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
