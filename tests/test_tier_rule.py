"""The one tier rule (`simulator.tier_rule`): `predict --workload`, the fit report, `settings seed`,
what `GET /v1/settings` serves and the dashboard's `predicted` give every GPU one tier and target;
the service's policy finds nothing to correct in a GPU that measures what the rule predicts; and
seeding another game replaces seeds, never what was learned or pinned (unless forced)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from device_profiles import get_profile
from device_profiles.store import DEFAULT_ID
from simulator.fit.gpu import fleet_profiles
from simulator.tier_rule import game_tiers
from simulator.workload import DEFAULT_GAME, game_workload, save_workload, with_pixel_work, workload_label

from .servers import ADMIN, DASH, FIDELITY, HTTP, Server, base_env

# measured on five phones (as tests/test_workload_fit.py's): enough for a fit with a fleet table
MEASURED = ("gpu,device,tier,avg_fps,sustained_fps,minutes,fps_cap\n"
            "adreno-330,,ultra,9.5,,,\n"
            "Adreno (TM) 530,,ultra,31,28,10,60\n"
            "mali-t760mp8,,ultra,20.5,,,\n"
            "apple-a13,,ultra,59.6,,,60\n"
            "mali-g52mp1,,high,14,,,\n")


def fidelity(*args: str) -> str:
    r = subprocess.run([FIDELITY, *args], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (args, r.stderr[-2000:])
    return r.stdout


def test_predict_fit_report_seed_and_server_agree_on_every_gpu(tmp_path: Path) -> None:
    """Done when (issue 26): after seeding a fitted game, for every profile, `predict --workload`
    (the same game), the fit report's table and `GET /v1/settings` (a real server) give one tier
    and target, and so does the dashboard's `predicted`; GPUs no profile knows get the fallback."""
    m = tmp_path / "measured.csv"
    m.write_text(MEASURED)
    game = tmp_path / "my_game.toml"
    report = json.loads(fidelity("workload", "fit", "--measurements", str(m), "--out", str(game),
                                 "--bootstrap", "0", "--json"))
    fitted = {r["profile"]: r for r in report["fleet"]}
    predicted = {r["device"]: r for r in json.loads(
        fidelity("predict", "--device", "all", "--workload", str(game), "--json"))}
    db = f"sqlite:///{tmp_path / 'svc.sqlite3'}"
    seeded = json.loads(fidelity("settings", "seed", "--database-url", db, "--workload", str(game),
                                 "--json"))
    ids = [p.id for p in fleet_profiles()]
    assert sorted(fitted) == sorted(predicted) == sorted(ids) and len(ids) >= 100
    seeds = {s["profile"]: s for s in seeded["seeds"]}
    assert set(seeds) == {*ids, DEFAULT_ID} and seeded["written"] == len(seeds)

    with Server(db, base_env(FIDELITY_WORKLOAD=str(game))) as srv:
        served = {}
        for pid in ids:
            p = get_profile(pid)
            r = HTTP.get(f"{srv.url}/v1/settings", timeout=10, params={
                "gpu": p.renderer_strings[0] if p.renderer_strings else p.id, "device_model": p.device.name})
            r.raise_for_status()
            served[pid] = r.json()
        unknown = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": "Acme Quantum GPU 9000"},
                            timeout=10).json()
        dash = HTTP.get(f"{srv.url}/v1/dashboard", headers=ADMIN, timeout=60).json()
        page = HTTP.get(f"{srv.url}/dashboard/gpus/adreno-530", headers=DASH, timeout=60)
        page.raise_for_status()

    disagree = []
    for pid in ids:
        answers = {"predict": (predicted[pid]["tier"], predicted[pid]["target_fps"]),
                   "fit report": (fitted[pid]["tier"], fitted[pid]["target_fps"]),
                   "seed": (seeds[pid]["tier"], seeds[pid]["target_fps"]),
                   "served": (served[pid]["tier"], served[pid]["target_fps"])}
        if len(set(answers.values())) != 1 or served[pid]["profile"] != pid:
            disagree.append(f"{pid}: {answers} (served as {served[pid]['profile']})")
        # one simulation behind both tables: the same settled figures
        assert predicted[pid]["settled_fps"] == fitted[pid]["settled_fps"], pid
    assert disagree == [], "\n".join(disagree)
    # the rule differs by GPU on this game: the agreement is not one tier for all
    assert len({v["tier"] for v in predicted.values()}) >= 3
    assert unknown["profile"] == DEFAULT_ID and (unknown["tier"], unknown["target_fps"]) == (
        seeds[DEFAULT_ID]["tier"], seeds[DEFAULT_ID]["target_fps"]) == ("very-low", 30)
    # the dashboard's predicted tier is the rule's too, beside what is served
    dash_pred = {g["profile"]: g["predicted"] for g in dash["gpus"]}
    assert {pid: (dash_pred[pid]["tier"], dash_pred[pid]["target_fps"]) for pid in ids} == {
        pid: (predicted[pid]["tier"], predicted[pid]["target_fps"]) for pid in ids}
    assert dash_pred[DEFAULT_ID]["settled_fps"] is None
    # and the GPU's page says it, beside the tier served
    a530 = predicted["adreno-530"]
    want = f'data-field="predicted">{a530["tier"]} at {a530["target_fps"]} FPS'
    assert want in page.text
    # the talk's algorithm as played is shown beside the rule, labelled, and is not what is served
    assert all(set(v["talk"]) >= {"tier", "target_fps", "stable_fps"} for v in predicted.values())


@pytest.mark.parametrize("pixel_work", [1.0, 0.5])
def test_the_policy_finds_nothing_to_correct_in_a_gpu_that_measures_the_rule(pixel_work: float) -> None:
    """At seed time nothing in the service contradicts the rule: a long, on-target session on the
    seeded tier whose uncapped probe measures the rule's settled FPS neither misses (where the
    tier holds the margin) nor has room for the next tier by the policy's own per-GPU table
    (`service.ladder`), so the policy would not step a correctly predicted GPU either way."""
    from service.config import ServiceSettings
    from service.ladder import TierLadder
    from service.rollups import flags

    w = game_workload(DEFAULT_GAME)
    w = w if pixel_work == 1.0 else with_pixel_work(w, pixel_work)
    ladder, cfg = TierLadder.from_workload(w), ServiceSettings()
    wrong, held = [], 0
    for pid, a in game_tiers(w).items():
        if a.settled_fps is None:
            continue
        f = flags({"tier": a.tier, "target_fps": a.target_fps, "final_tier": a.tier, "on_target": True,
                   "probe_fps": a.settled_fps, "duration_s": cfg.policy_up_min_session_s, "profile_id": pid},
                  ladder, cfg)
        held += a.holds
        if f.room or (a.holds and f.missed):
            wrong.append((pid, a, f))
    assert wrong == []
    assert held >= 50  # most GPUs hold a tier: the check is not vacuous


def test_one_gpu_gets_what_the_fleet_gives_it_and_the_answer_is_cached(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A GPU predicted alone (as `predict --device X` does) gets what it gets in the whole fleet's
    batch; `game_tiers` keeps the fleet's answer in the user cache, keyed by what it depends on,
    and a process that finds it there gets the same answer without simulating."""
    from simulator import tier_rule

    monkeypatch.setenv("FIDELITY_TIER_RULE_CACHE", str(tmp_path))
    w = game_workload(DEFAULT_GAME)
    path = tier_rule.cache_file(w, 0, fleet_profiles())
    assert path is not None and path.parent == tmp_path and not path.exists()
    monkeypatch.setattr(tier_rule, "_CACHE", {})
    fleet = game_tiers(w)
    assert path.is_file() and game_tiers(game_workload(DEFAULT_GAME).model_copy()) is fleet
    for pid in ("adreno-530", "mali-g72mp3", "apple-a11"):
        assert tier_rule.choose_tiers(w, [get_profile(pid)])[0].choice(w) == fleet[pid]
    monkeypatch.setattr(tier_rule, "_CACHE", {})

    def no_simulation(*_: object, **__: object) -> None:
        raise AssertionError("simulated although the answer was cached")

    monkeypatch.setattr(tier_rule, "choose_tiers", no_simulation)
    assert game_tiers(w) == fleet and list(game_tiers(w)) == list(fleet)
    assert tier_rule.cache_file(with_pixel_work(w, 0.9), 0, fleet_profiles()) != path
    assert tier_rule.cache_file(w, 1, fleet_profiles()) != path
    monkeypatch.setenv("FIDELITY_TIER_RULE_CACHE", "off")
    assert tier_rule.cache_file(w, 0, fleet_profiles()) is None


# -- seeding a new game ------------------------------------------------------------------------
def _rows(url: str) -> tuple[dict[str, tuple[str, int, str, bool]], dict[str, str]]:
    """Every GPU's settings for every release (tier, target, source, pinned), and the reason of
    its last change."""
    from service import store
    from service.db import make_engine, session_factory

    engine = make_engine(url)
    with session_factory(engine)() as s:
        out = {pid: (c.tier, c.target_fps, c.source, c.override) for pid, c in store.all_current(s).items()}
        reasons = {c.profile_id: c.reason for c in store.history(s)}  # oldest first: the last wins
    engine.dispose()
    return out, reasons


def test_seeding_another_game_replaces_its_seeds_and_keeps_what_was_learned(database_url: str) -> None:
    """Done when (issue 26, item 2): on a database seeded from one game, seeding another replaces
    the seeds that differ and says which (from what, to what), keeps what the policy learned and
    an admin's pin unless forced, and names the game by name and content hash."""
    from service import store
    from service.db import make_engine, session_factory, upgrade
    from service.seed import simulate_seeds, write_seeds

    first = game_workload(DEFAULT_GAME)
    other = with_pixel_work(first, 0.5)  # a lighter game: many GPUs get a higher tier
    base = {sd.profile_id: sd for sd in simulate_seeds()}
    new = {sd.profile_id: sd for sd in simulate_seeds(workload=other)}
    changed = sorted(p for p in new if (new[p].tier, new[p].target_fps) != (base[p].tier, base[p].target_fps))
    assert len(changed) >= 10
    learned, pinned = changed[0], changed[1]
    upgrade(database_url)
    engine = make_engine(database_url)
    factory = session_factory(engine)
    try:
        with factory() as s, s.begin():
            rep = write_seeds(s, list(base.values()))
            assert sorted(rep.new) == sorted(base) and not rep.replaced and not rep.kept
            store.change(s, learned, "ultra", 30, "policy", "test: learned")
            store.set_override(s, pinned, "low", 30, "test: pinned")
        with factory() as s, s.begin():
            rep = write_seeds(s, list(new.values()))
        assert sorted(r.profile_id for r in rep.replaced) == sorted(set(changed) - {learned, pinned})
        for r in rep.replaced:
            assert (r.from_tier, r.from_target_fps, r.from_workload) == (
                base[r.profile_id].tier, base[r.profile_id].target_fps, workload_label(first))
            assert (r.to_tier, r.to_target_fps) == (new[r.profile_id].tier, new[r.profile_id].target_fps)
        assert dict(rep.kept) == {learned: "learned by the policy", pinned: "pinned by an admin"}
        assert not rep.new and len(rep.unchanged) == len(new) - len(changed)
        rows, reasons = _rows(database_url)
        assert rows[learned][:3] == ("ultra", 30, "policy")
        assert rows[pinned][:2] == ("low", 30) and rows[pinned][3]
        for r in rep.replaced:
            assert rows[r.profile_id] == (r.to_tier, r.to_target_fps, "seed", False)
            assert reasons[r.profile_id].startswith(f"seed: tier rule, workload {workload_label(other)}")

        with factory() as s, s.begin():  # the same game again: nothing to do
            again = write_seeds(s, list(new.values()))
        assert again.written == 0 and dict(again.kept) == dict(rep.kept)

        with factory() as s, s.begin():  # forced: the learned tier and the pin give way too
            forced = write_seeds(s, list(new.values()), force=True)
        assert sorted(r.profile_id for r in forced.replaced) == sorted([learned, pinned]) and not forced.kept
        rows, _ = _rows(database_url)
        for pid in (learned, pinned):
            assert rows[pid] == (new[pid].tier, new[pid].target_fps, "seed", False)
    finally:
        engine.dispose()


def test_seed_cli_prints_what_it_replaced_and_kept(tmp_path: Path) -> None:
    """`settings seed --workload my_game.toml` on a database seeded from the default game: one
    line per seed replaced (from what game, to what) and per GPU kept; the reasons stored name
    the game by name and content hash, never the path of the (temporary) file it came from."""
    from service import store
    from service.db import make_engine, session_factory

    db = f"sqlite:///{tmp_path / 's.sqlite3'}"
    n = len(game_tiers(game_workload(DEFAULT_GAME)))
    first = fidelity("settings", "seed", "--database-url", db)
    assert first.startswith(f"seeded {n} of {n} GPUs from {workload_label(game_workload(DEFAULT_GAME))}")
    engine = make_engine(db)
    with session_factory(engine)() as s, s.begin():
        store.change(s, "adreno-530", "very-low", 30, "policy", "test: learned")
    other = with_pixel_work(game_workload(DEFAULT_GAME), 0.5)
    (tmp_path / "tmpab12cd").mkdir()  # as a demo's temporary file would be
    path = save_workload(other, tmp_path / "tmpab12cd" / "my_game.toml")
    text = fidelity("settings", "seed", "--database-url", db, "--workload", str(path))
    old, want = game_tiers(game_workload(DEFAULT_GAME)), game_tiers(other)
    moved = [p for p in want if p != "adreno-530" and (want[p].tier, want[p].target_fps) != (
        old[p].tier, old[p].target_fps)]
    assert f"seeded {len(moved)} of {n} GPUs from {workload_label(other)} (0 new, {len(moved)} replaced" in text
    assert "1 kept what the policy learned or an admin pinned: --force replaces them" in text
    for p in moved:
        assert (f"  replaced {p}: {old[p].tier} at {old[p].target_fps} FPS (seeded from "
                f"{workload_label(game_workload(DEFAULT_GAME))}) -> {want[p].tier} at {want[p].target_fps} FPS"
                ) in text
    assert (f"  kept adreno-530: learned by the policy (the seed would be {want['adreno-530'].tier} at "
            f"{want['adreno-530'].target_fps} FPS)") in text
    with session_factory(engine)() as s:
        reasons = [c.reason for c in store.history(s) if c.profile_id in moved]
    engine.dispose()
    assert len(reasons) == 2 * len(moved) and all("tmpab12cd" not in r and str(path) not in r for r in reasons)
