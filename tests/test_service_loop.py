"""The closed loop: simulated devices as HTTP clients of a real server, and the policy learning."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import httpx

from client.fleet import run_loop
from device_profiles import get_profile
from service import store
from service.db import make_engine, session_factory
from simulator.workload import game_workload

from .servers import ADMIN_TOKEN, API_KEY, DASHBOARD_TOKEN, FIDELITY, Server, simulated_seeds

TIERS = [t.name for t in game_workload().tiers]


def test_a_mis_seeded_gpu_converges_and_a_right_one_stays(server: Server) -> None:
    """Seeded two tiers away from what the simulator gives it (too high where the ladder allows it,
    too low for a GPU that the measured arena puts at the top), the GPU walks back one tier per round."""
    seeds = {s.profile_id: s for s in simulated_seeds()}
    wrong, right = "adreno-320", "adreno-530"
    true_tier = seeds[wrong].tier
    i = TIERS.index(true_tier)
    step = 2 if i + 2 < len(TIERS) else -2
    direction = "step down" if step > 0 else "step up"
    engine = make_engine(server.database_url)
    with session_factory(engine)() as s, s.begin():
        store.change(s, wrong, TIERS[i + step], 30, "seed", "test: two tiers off")
    engine.dispose()
    rounds = 5 if step > 0 else 8  # stepping up needs twice the evidence and a cooldown per step
    table = run_loop(server.url, [get_profile(wrong), get_profile(right)], rounds=rounds,
                     installs=4, minutes=15, seed=0, api_key=API_KEY, admin_token=ADMIN_TOKEN,
                     log=lambda *_: None)
    served = [r.tier for r in table[wrong]]
    assert served[0] == TIERS[i + step]
    ranks = [TIERS.index(t) for t in served]
    if step > 0:  # too high costs frames: one tier per round, never past the right one, then it stays
        assert served[2] == true_tier and set(served[2:]) == {true_tier}, served
    else:  # too low costs only looks: the policy steps up more cautiously, never past the right one
        assert ranks == sorted(ranks) and served[-1] == true_tier and max(ranks) == i, served
    assert {r.tier for r in table[right]} == {seeds[right].tier}
    assert len({r.version for r in table[right]}) == 1
    hist = httpx.get(f"{server.url}/v1/dashboard",
                     headers={"Authorization": f"Bearer {DASHBOARD_TOKEN}"}).json()
    g = next(x for x in hist["gpus"] if x["profile"] == wrong)
    assert [c["reason"].split(":")[0] for c in g["changes"][-2:]] == [direction, direction]


def test_fleet_server_cli(server: Server) -> None:
    r = subprocess.run(
        [FIDELITY, "fleet", "--server", server.url, "--devices", "adreno-330,apple-a13",
         "--rounds", "2", "--installs", "2", "--minutes", "3", "--api-key", API_KEY,
         "--admin-token", ADMIN_TOKEN],
        capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "adreno-330" in r.stdout and "r2 tier" in r.stdout
    # another seed: its sessions are new ones (the same session ids with other content would be 409s)
    js = subprocess.run([FIDELITY, "fleet", "--server", server.url, "--devices", "adreno-330", "--rounds", "1",
                         "--installs", "1", "--minutes", "2", "--seed", "7", "--api-key", API_KEY, "--json"],
                        capture_output=True, text=True, timeout=300)
    assert js.returncode == 0, js.stderr
    rows = json.loads(js.stdout)["adreno-330"]  # all of stdout is the document: no round lines
    assert len(rows) == 1 and rows[0]["tier"] and len(rows[0]["on_target_pct"]) == 1
    bad = subprocess.run([FIDELITY, "fleet", "--server", server.url, "--devices", "adreno-330",
                          "--api-key", "wrong", "--rounds", "1", "--minutes", "1"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "403" in bad.stderr and "Traceback" not in bad.stderr
    down = subprocess.run([FIDELITY, "fleet", "--server", "http://127.0.0.1:9", "--devices",
                           "adreno-330", "--api-key", "k", "--rounds", "1", "--minutes", "1"],
                          capture_output=True, text=True, timeout=300)
    assert down.returncode == 2 and "Traceback" not in down.stderr


def test_settings_seed_cli_keeps_learned_settings(database_url: str) -> None:
    from .servers import reset_database

    reset_database(database_url)
    engine = make_engine(database_url)
    with session_factory(engine)() as s, s.begin():
        store.change(s, "adreno-530", "very-low", 30, "policy", "test: learned")
    r = subprocess.run([FIDELITY, "settings", "seed", "--database-url", database_url,
                        "--minutes", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with session_factory(engine)() as s:
        assert store.learned(s, "adreno-530") == ("very-low", 30)
    engine.dispose()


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


def test_serve_says_how_to_enable_ingest(tmp_path: Path) -> None:
    srv = Server(f"sqlite:///{tmp_path / 'x.sqlite3'}", {"FIDELITY_API_KEYS": "",
                                                         "FIDELITY_ADMIN_TOKEN": ""})
    srv.start()
    try:
        assert httpx.get(f"{srv.url}/healthz").status_code == 200
    finally:
        srv.stop()
    assert srv.proc is not None and srv.proc.stderr is not None
    err = srv.proc.stderr.read().decode()
    assert "FIDELITY_API_KEYS" in err and "FIDELITY_ADMIN_TOKEN" in err
