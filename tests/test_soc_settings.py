"""Per-SoC settings (service/soc_settings.py): the row key, which row a device is served, the shared
version sequence, the seeds, and a real server serving a SoC's row and checking reports of it."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import create_engine, select

from service.tables import SessionReport

from .servers import ADMIN, HTTP, KEY, Server, session_report, set_settings

INGEST = "/v1/analytics/sessions"
GPU = "Adreno (TM) 650"
POCO = "Xiaomi Poco F3"  # Snapdragon 870: Adreno 650 at 670 MHz (the profile's S20: 865, 587 MHz)
ROW = "adreno-650@snapdragon-870"
GAME = "arena"


def test_keys() -> None:
    from device_profiles.socs import socs
    from service.soc_settings import gpu_of, key, slug, soc_key

    assert slug("Snapdragon 8+ Gen 1") == "snapdragon-8plus-gen-1"
    assert key("adreno-650", "Snapdragon 870") == ROW and gpu_of(ROW) == "adreno-650"
    assert gpu_of("adreno-650") == "adreno-650"
    assert soc_key("adreno-650", POCO) == (ROW, "Snapdragon 870")
    assert soc_key("adreno-650", "Snapdragon 870") == (ROW, "Snapdragon 870")
    assert soc_key("adreno-530", POCO) is None  # that SoC ships another GPU: the GPU's settings
    assert soc_key("adreno-650", "Phone Nobody Makes") is None and soc_key("adreno-650", " ") is None
    keys = [key(s.profile_id, s.soc) for s in socs() if s.profile_id]
    assert len(set(keys)) == len(keys) and max(map(len, keys)) <= 64  # settings.profile_id is 64


def test_row_to_serve() -> None:
    from service.soc_settings import row_to_serve
    from service.store import Current

    def cur(pid: str, override: bool = False) -> Current:
        return Current(pid, "*", "high", 60, 1, "seed", override)

    rows = {("adreno-650", "*"): cur("adreno-650"), (ROW, "*"): cur(ROW)}

    def peek(pid: str, rel: str) -> Current | None:
        return rows.get((pid, "*"))

    assert row_to_serve("adreno-650", ROW, peek, "") == ROW
    assert row_to_serve("adreno-650", None, peek, "") == "adreno-650"
    assert row_to_serve("adreno-650", "adreno-650@snapdragon-865", peek, "") == "adreno-650"
    rows[("adreno-650", "*")] = cur("adreno-650", override=True)  # a pin on the GPU wins
    assert row_to_serve("adreno-650", ROW, peek, "") == "adreno-650"


@pytest.mark.both_backends
def test_versions_are_one_sequence_per_gpu(database_url: str) -> None:
    """A SoC's row draws its versions from its GPU's sequence, so (GPU, version) names one thing
    (the prefix match is SQL: LIKE with its escape, on either backend)."""
    from service import store
    from service.db import make_engine, session_factory, upgrade

    upgrade(database_url)
    engine = make_engine(database_url)
    with session_factory(engine)() as s, s.begin():
        other = store.change(s, "adreno-640", "high", 30, "seed", "t").version
        a = store.change(s, "adreno-650", "high", 60, "seed", "t").version
        b = store.change(s, ROW, "ultra", 60, "seed", "t").version
        c = store.change(s, "adreno-650", "medium", 60, "seed", "t").version
        d = store.change(s, "adreno-640", "low", 30, "seed", "t").version  # another GPU: its own
        e = store.change(s, "adreno-650@snapdragon-865", "low", 30, "seed", "t").version
        got = store.served_at(s, [("adreno-650", b), (ROW, b), (ROW, c)])
        s.rollback()
    engine.dispose()
    assert (b, c, e) == (a + 1, a + 2, a + 3) and d == other + 1
    assert set(got) == {(ROW, b)} and got[(ROW, b)].tier == "ultra"


def test_soc_seeds_only_where_the_rule_differs() -> None:
    from service.seed import simulate_seeds, simulate_soc_seeds
    from service.soc_settings import gpu_of, key
    from simulator.tier_rule import soc_tiers
    from simulator.workload import game_workload

    # the arena as measured (not the default game, anchored on published figures, where every SoC
    # the table has a figure for gets its GPU's answer): Adreno 610 in the Snapdragon 680 is not
    # the 662's
    gpu = simulate_seeds(workload=GAME)
    by = {sd.profile_id: sd for sd in gpu}
    socs = simulate_soc_seeds(gpu, workload=GAME, stored=["adreno-999@nowhere"])
    answers = {key(pid, soc): a for (pid, soc), a in soc_tiers(game_workload(GAME)).items()}
    assert socs, "no SoC where the rule answers otherwise: nothing here is tested"
    for sd in socs:
        g = by[gpu_of(sd.profile_id)]
        assert (sd.tier, sd.target_fps) != (g.tier, g.target_fps)
        assert (sd.tier, sd.target_fps) == (answers[sd.profile_id].tier, answers[sd.profile_id].target_fps)
        assert sd.reason.startswith("seed: tier rule") and "its GPU clock and CPU" in sd.reason
    same = [k for k, a in answers.items()
            if (a.tier, a.target_fps) == (by[gpu_of(k)].tier, by[gpu_of(k)].target_fps)]
    assert not {sd.profile_id for sd in socs} & set(same)
    # a SoC row stored earlier that the rule no longer sets apart gets its GPU's seed
    if same:
        again = {sd.profile_id: sd for sd in simulate_soc_seeds(gpu, workload=GAME, stored=[same[0]])}
        g = by[gpu_of(same[0])]
        assert (again[same[0]].tier, again[same[0]].target_fps) == (g.tier, g.target_fps)
        assert "no longer sets this SoC apart" in again[same[0]].reason


def _get(url: str, **params: str) -> dict:
    r = HTTP.get(f"{url}/v1/settings", params={"gpu": GPU, **params}, timeout=10)
    assert r.status_code == 200, r.text
    return dict(r.json())


def _post(url: str, *reports: dict) -> tuple[int, str]:
    r = HTTP.post(f"{url}{INGEST}", json={"sessions": list(reports)}, headers=KEY, timeout=30)
    return r.status_code, r.text


def _stored(url: str) -> dict[str, str]:
    engine = create_engine(url)
    with engine.connect() as c:
        got = {sid: pid for sid, pid in c.execute(select(SessionReport.session_id, SessionReport.profile_id))}
    engine.dispose()
    return got


def test_a_real_server_serves_the_socs_row_and_checks_reports_against_it(server: Server) -> None:
    url = server.url
    set_settings(server.database_url, "adreno-650", "medium", 30)
    v_soc = set_settings(server.database_url, ROW, "ultra", 60, reason="test: the 870's own")
    gpu_only = _get(url)
    assert (gpu_only["tier"], gpu_only["target_fps"], gpu_only["soc"]) == ("medium", 30, "")
    poco = _get(url, device_model=POCO)
    assert (poco["tier"], poco["target_fps"], poco["settings_version"]) == ("ultra", 60, v_soc)
    assert poco["soc"] == "Snapdragon 870" and poco["profile"] == "adreno-650"
    assert _get(url, device_model="Snapdragon 870")["tier"] == "ultra"
    # an unknown device, a SoC without a row of its own, a SoC of another GPU: the GPU's settings
    for dm in ("Phone Nobody Makes", "Xiaomi Mi 10 Pro", "Samsung Galaxy S7 (Snapdragon 820)"):
        got = _get(url, device_model=dm)
        assert (got["tier"], got["settings_version"], got["soc"]) == (
            "medium", gpu_only["settings_version"], "")

    # reports: each checked against what its version served to it
    on_soc = session_report("s-soc", {**poco, "gpu": GPU}, device_model=POCO, install_id="i-1")
    assert _post(url, on_soc)[0] == 200
    on_gpu = session_report("s-gpu", {**gpu_only, "gpu": GPU}, device_model=POCO, install_id="i-2")
    assert _post(url, on_gpu)[0] == 200  # the GPU's version, served before its SoC had a row
    wrong = session_report("s-wrong", {**poco, "gpu": GPU, "tier": "medium"}, device_model=POCO,
                           install_id="i-3")
    status, text = _post(url, wrong)
    assert status == 422 and "is not what settings_version" in text
    stranger = session_report("s-stranger", {**poco, "gpu": GPU}, device_model="Phone Nobody Makes",
                              install_id="i-4")
    status, text = _post(url, stranger)  # the SoC's version was never served to a phone without it
    assert status == 422 and "never served to adreno-650" in text
    stored = _stored(server.database_url)
    assert stored == {"s-soc": ROW, "s-gpu": "adreno-650"}  # each the evidence of the row that served it

    # an admin pin on the GPU is for every phone with it
    r = HTTP.put(f"{url}/v1/admin/gpus/adreno-650/settings", headers=ADMIN,
                 json={"tier": "low", "target_fps": 30, "reason": "test: pin"}, timeout=10)
    assert r.status_code == 200, r.text
    pinned = _get(url, device_model=POCO)
    assert (pinned["tier"], pinned["soc"], pinned["match"]) == ("low", "", "override")


def test_seed_cli_writes_soc_rows(tmp_path: Path) -> None:
    """`settings seed` stores the GPUs' rows and a row per SoC where the rule differs, and says so."""
    import json
    import subprocess
    import sys

    from service import store
    from service.db import make_engine, session_factory
    from service.seed import simulate_seeds, simulate_soc_seeds
    from service.soc_settings import SEP

    fidelity = str(Path(sys.executable).with_name("fidelity"))
    db = f"sqlite:///{tmp_path / 's.sqlite3'}"
    p = subprocess.run([fidelity, "settings", "seed", "--database-url", db, "--workload", GAME, "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    want = {sd.profile_id: (sd.tier, sd.target_fps)
            for sd in simulate_soc_seeds(simulate_seeds(workload=GAME), workload=GAME)}
    assert sorted(rep["socs"]["new"]) == sorted(want) and want
    engine = make_engine(db)
    with session_factory(engine)() as s:
        rows = {k: (c.tier, c.target_fps) for k, c in store.all_current(s).items() if SEP in k}
    engine.dispose()
    assert rows == want
    again = subprocess.run([fidelity, "settings", "seed", "--database-url", db, "--workload", GAME],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and f"per SoC: {len(want)} rows" in again.stdout
    assert "0 written" in again.stdout
