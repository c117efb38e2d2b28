"""`fidelity demo`, the README's main job, end to end (its own file: the longest tests of the
suite, run beside the service loop's rather than after them): the rollouts story and the fleet
story, each checked against the dashboard JSON, each GPU page and what the service serves."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

from device_profiles import get_profile
from simulator.workload import game_workload

from .servers import (
    DASH,
    FIDELITY,
    HTTP,
    Server,
    base_env,
)

TIERS = [t.name for t in game_workload().tiers]


_ENTRY = re.compile(r"([\w.+-]+) ([\w-]+) \(v(\d+)(?:, canary ([\w-]+) to (\d+) %)?\)")
_SERVED_ROW = re.compile(r'<tr data-release="([^"]+)">.*?<td data-field="tier">([^<]*)</td>.*?'
                         r'data-field="settings_version">([^<]*)</td>.*?<td data-field="canary">([^<]*)</td>',
                         re.S)


def _printed_final_state(stdout: str) -> dict[str, tuple]:
    """The demo's printed final state: {GPU: (tier, version, canary tier, canary %)}."""
    part = stdout.split("final state:")[1].split("\ndone in")[0]
    out = {}
    for line in part.splitlines()[1:]:
        if line.startswith("   ") and " FPS: " in line:
            for pid, tier, v, ctier, cshare in _ENTRY.findall(line.split(" FPS: ", 1)[1]):
                out[pid] = (tier, int(v), ctier or None, int(cshare) if cshare else None)
    return out


def _served(entry: dict) -> tuple:
    c = entry.get("canary")
    return (entry["tier"], entry["settings_version"], c["tier"] if c else None,
            round(100 * c["share"]) if c else None)


def _final_state_agrees(stdout: str, out: Path, release: str) -> int:
    """The printed final state == the demo's dashboard JSON == the dashboard JSON and every GPU
    page ("What each release gets now") of a server started on the demo's database == what
    GET /v1/settings serves a control install of that release. Returns the GPUs checked."""
    from client.fleet import renderer_string

    printed = _printed_final_state(stdout)
    written = json.loads((out / "dashboard.json").read_text())
    in_json = {g["profile"]: _served(next(e for e in g["served"] if e["app_version"] == release))
               for g in written["gpus"] if g["profile"] in printed}
    assert printed and in_json == printed
    srv = Server(f"sqlite:///{out / 'demo.sqlite3'}", base_env(FIDELITY_ROLLOUTS="true"))
    srv.start()
    try:
        doc = HTTP.get(f"{srv.url}/v1/dashboard", headers=DASH, timeout=60).json()
        fresh = {g["profile"]: g for g in doc["gpus"]}
        for pid, want in printed.items():
            assert _served(next(e for e in fresh[pid]["served"] if e["app_version"] == release)) == want, pid
            html = HTTP.get(f"{srv.url}/dashboard/gpus/{pid}", headers=DASH, timeout=60).text
            rows = {rel: (tier, int(v), canary) for rel, tier, v, canary in _SERVED_ROW.findall(html)}
            tier, v, canary = rows[release]
            assert (tier, v) == want[:2], (pid, rows[release], want)
            assert canary == "none" if want[2] is None else canary.startswith(f"{want[2]} at "), (pid, canary)
            p = get_profile(pid)  # asked as the demo's installs ask (the device picks the configuration)
            answer = HTTP.get(f"{srv.url}/v1/settings", timeout=60, params={
                "gpu": renderer_string(p), "device_model": p.device.name, "app_version": release}).json()
            assert (answer["tier"], answer["settings_version"]) == want[:2], (pid, answer)
    finally:
        srv.stop()
    return len(printed)


def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    """The demo's two stories (issue 15): the policy's step up with room is promoted, the admin's
    rollout two tiers too high for a weak GPU is reverted; both with their statistics."""
    r = subprocess.run([FIDELITY, "demo", "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "server stopped" in r.stdout and "seeded one tier low on purpose" in r.stdout
    dash = json.loads((tmp_path / "dashboard.json").read_text())
    rollouts = [ro for g in dash["gpus"] for ro in g["rollouts"]]
    admin = [ro for ro in rollouts if ro["source"] == "admin"]
    assert len(admin) == 1 and admin[0]["status"] == "reverted"
    assert TIERS.index(admin[0]["canary"]["tier"]) == TIERS.index(admin[0]["control"]["tier"]) + 2
    revert = admin[0]["decisions"][-1]
    assert revert["action"] == "revert" and any(
        m["z_harm"] >= m["boundary_harm"] for m in revert["statistics"]["metrics"])
    ups = [ro for ro in rollouts if ro["source"] == "policy" and ro["direction"] == "up"]
    assert ups and all(ro["status"] == "promoted" for ro in ups)
    assert [d["share_to"] for d in ups[0]["decisions"] if d["action"] == "promote"][-1] == 1.0
    assert f"rollout {admin[0]['id']} on" in r.stdout and "REVERTED" in r.stdout and "PROMOTED" in r.stdout
    # a round line counts the rollouts the policy started apart from the changes everyone got (the
    # promotions to 100 %): a canary at 20 % is not a settings change
    rounds = re.findall(r"^round \d+/\d+: \d+ sessions posted, (\d+) rollouts started, (\d+) settings changed$",
                        r.stdout, re.M)
    assert len(rounds) == 4, r.stdout
    assert sum(int(a) for a, _ in rounds) == sum(1 for ro in rollouts if ro["source"] == "policy")
    assert sum(int(b) for _, b in rounds) == sum(1 for ro in rollouts if ro["status"] == "promoted")
    # the final state it prints is the dashboard's and each GPU page's, and what the service serves;
    # the reverted canary is history: not served, not a change of what everyone gets
    assert _final_state_agrees(r.stdout, tmp_path, "fidelity-sim") == 3
    weak = next(g for g in dash["gpus"] if g["profile"] == admin[0]["profile"])
    assert all(e["canary"] is None for e in weak["served"])
    assert all(c["rollout"] == admin[0]["id"] for c in weak["changes"]
               if c["to_tier"] == admin[0]["canary"]["tier"])


def _steps(stdout: str) -> list[str]:
    """The demo's story as printed, less what names this run (paths, port, wall time)."""
    return [line for line in stdout.splitlines()
            if not line.startswith(("1. database", "3. server on", "done in")) and "written to" not in line]


def test_the_same_seed_tells_the_same_rollouts_story(tmp_path: Path) -> None:
    """Every figure the rollouts story prints follows from --seed: the rollouts' arms come from it
    too (they were drawn at random: the canary installs, the looks' statistics and once the admin
    rollout's fate moved from run to run), so two runs print the same story."""
    runs = [subprocess.run([FIDELITY, "demo", "--seed", "3", "--out", str(tmp_path / str(k))],
                           capture_output=True, text=True, timeout=300) for k in range(2)]
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    first, second = (_steps(r.stdout) for r in runs)
    assert any("revert at look" in line for line in first)
    assert first == second


def test_demo_fleet_story_runs_end_to_end(tmp_path: Path) -> None:
    """The fleet story (issue 12 on main): every GPU that can run the game through the loop, two of
    them seeded two tiers off on purpose; the fleet spreads over the whole ladder."""
    r = subprocess.run([FIDELITY, "demo", "--story", "fleet", "--rounds", "2", "--installs", "2",
                        "--minutes", "5", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "server stopped" in r.stdout and "mis-seeded on purpose" in r.stdout
    # rollouts are off: every change is applied to everyone, and the round lines say only that
    assert len(re.findall(r"^round \d+/2: \d+ sessions posted, \d+ settings changed$", r.stdout, re.M)) == 2
    assert "rollouts started" not in r.stdout
    dash = json.loads((tmp_path / "dashboard.json").read_text())
    # every GPU that can run the game, and the installs with an unknown GPU (the default profile)
    from device_profiles import load_profiles

    gpus = sum(1 for p in load_profiles() if p.supported)
    assert gpus >= 95
    assert dash["totals"]["sessions"] == 2 * 2 * gpus
    # the new fleet spreads over the ladder: in the table, GPUs on every tier
    table = r.stdout.split("4. per GPU and round")[1].split("5. dashboard")[0]
    served = {cell.split()[0] for line in table.splitlines()[3:]
              for cell in line.split("|")[1:] if cell.strip()}
    assert served == {"very-low", "low", "medium", "high", "ultra"}, served
    # the summary says what the installs' release now gets, not the every-release default (which
    # per-release policy steps leave alone): the mis-seeded GPUs were stepped down from it
    seeded = dict(re.findall(r"([\w-]+) \(very-low -> ([\w-]+)\)", r.stdout))
    assert len(seeded) == 2, r.stdout
    now = dict(re.findall(r"^   ([\w-]+): now ([\w-]+) \(v\d+, release fidelity-sim\)", r.stdout, re.M))
    for gpu, wrong in seeded.items():
        assert gpu in now and now[gpu] != wrong, (gpu, now)
    # every GPU's final state, as printed, is the dashboard JSON's, each GPU page's and the service's
    assert _final_state_agrees(r.stdout, tmp_path, "fidelity-sim") == len(dash["gpus"])
