"""The closed loop: simulated devices as HTTP clients of a real server, and the policy learning."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from client.fleet import run_loop
from device_profiles import get_profile
from service import store
from service.db import make_engine, session_factory
from simulator.workload import game_workload

from .servers import (
    ADMIN_TOKEN,
    API_KEY,
    DASHBOARD_TOKEN,
    FIDELITY,
    HTTP,
    Server,
    simulated_seeds,
)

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
    hist = HTTP.get(f"{server.url}/v1/dashboard",
                     headers={"Authorization": f"Bearer {DASHBOARD_TOKEN}"}).json()
    g = next(x for x in hist["gpus"] if x["profile"] == wrong)
    assert [c["reason"].split(":")[0] for c in g["changes"][-2:]] == [direction, direction]


@pytest.mark.both_backends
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


@pytest.mark.both_backends
def test_settings_seed_cli_keeps_learned_settings(database_url: str) -> None:
    from .servers import reset_database

    reset_database(database_url)
    engine = make_engine(database_url)
    with session_factory(engine)() as s, s.begin():
        store.change(s, "adreno-530", "very-low", 30, "policy", "test: learned")
    r = subprocess.run([FIDELITY, "settings", "seed", "--database-url", database_url],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with session_factory(engine)() as s:
        assert store.learned(s, "adreno-530") == ("very-low", 30)
    engine.dispose()


def test_serve_says_how_to_enable_ingest(tmp_path: Path) -> None:
    srv = Server(f"sqlite:///{tmp_path / 'x.sqlite3'}", {"FIDELITY_API_KEYS": "",
                                                         "FIDELITY_ADMIN_TOKEN": ""})
    srv.start()
    try:
        assert HTTP.get(f"{srv.url}/healthz").status_code == 200
    finally:
        srv.stop()
    assert srv.proc is not None and srv.proc.stderr is not None
    err = srv.proc.stderr.read().decode()
    assert "FIDELITY_API_KEYS" in err and "FIDELITY_ADMIN_TOKEN" in err
