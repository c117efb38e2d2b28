"""The compiled parts of the fleet engine against what they replace: `fidelity`'s compiled step
against the `Fidelity` object stepping itself (every field it holds after a run), numpy's sums, and
the compiled code's cache key."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from device_profiles import load_profiles
from governors import Prior
from governors.fidelity import Fidelity
from governors.fixed import Fixed
from governors.fixed_capped import FixedCapped
from governors.stability import StabilityRule
from simulator.engine import run_batch
from simulator.run import RunConfig, context, device_for
from simulator.workload import DEFAULT_GAME, game_workload


class PythonFidelity(Fidelity):
    """The same governor, but not `Fidelity` itself: the engine calls its Python step."""


def _fleet(n: int) -> list:
    profiles = [p for p in load_profiles() if p.id != "generic-gles3-low"]
    return profiles[:: len(profiles) // n][:n]


def _governors(cls: type, devices: list, rule: StabilityRule | None, prior: Prior | None) -> list:
    w = game_workload(DEFAULT_GAME)
    out = []
    for d in devices:
        ctx = context(w, RunConfig(), prior, d.refresh_hz)
        out.append(cls(ctx if rule is None else dataclasses.replace(ctx, stability=rule)))
    return out


@pytest.mark.parametrize(("rule", "prior", "minutes", "seed"), [
    (None, None, 12.0, 1),
    (StabilityRule.with_window(6), None, 6.0, 2),  # short clocks: many probes, steps and phases
    (None, Prior(3, 30), 8.0, 3),  # the prior's verify path
    (StabilityRule.with_window(4), Prior(1, 60), 5.0, 4),
])
def test_compiled_fidelity_ends_holding_what_the_python_governor_holds(
        rule: StabilityRule | None, prior: Prior | None, minutes: float, seed: int) -> None:
    devices = [device_for(p.id, DEFAULT_GAME) for p in _fleet(16)]
    compiled = _governors(Fidelity, devices, rule, prior)
    python = _governors(PythonFidelity, devices, rule, prior)
    runs_c = run_batch(devices, compiled, minutes, seed, start_c=30.0 + seed)
    runs_p = run_batch(devices, python, minutes, seed, start_c=30.0 + seed)
    changed = 0
    for gc, gp, rc, rp in zip(compiled, python, runs_c, runs_p, strict=True):
        state_c, state_p = vars(gc), vars(gp)
        assert state_c.keys() == state_p.keys()
        for k in state_p:
            assert state_c[k] == state_p[k], (rc.device.id, k, state_c[k], state_p[k])
        assert rc.frames == rp.frames and np.array_equal(rc.hist, rp.hist)
        assert np.array_equal(rc.timeline.tier, rp.timeline.tier)
        np.testing.assert_array_equal(rc.timeline.soc_c, rp.timeline.soc_c)
        changed += gc.quality_changes
    assert changed > 0  # the runs did exercise the governor's moves


def test_a_fidelity_run_twice_keeps_its_history_as_the_python_step_does() -> None:
    devices = [device_for(p.id, DEFAULT_GAME) for p in _fleet(4)]
    compiled = _governors(Fidelity, devices, None, None)
    python = _governors(PythonFidelity, devices, None, None)
    for govs in (compiled, python):
        run_batch(devices, govs, 3.0, 1)
        run_batch(devices, govs, 2.0, 2)  # the second session: the engine's Python path
    for a, b in zip(compiled, python, strict=True):
        assert vars(a) == vars(b)
        assert [p.name for p in a.phases].count("probe") == 2


class PythonFixed(Fixed):
    """`fixed`, but not `Fixed` itself: the engine calls its Python step every tick."""


class PythonFixedCapped(FixedCapped):
    """`fixed-capped`, but not `FixedCapped` itself."""


@pytest.mark.parametrize(("compiled", "python", "tier"), [
    (Fixed, PythonFixed, None), (FixedCapped, PythonFixedCapped, None), (FixedCapped, PythonFixedCapped, 1)])
def test_fixed_governors_run_compiled_as_they_run_stepped(compiled: type, python: type,
                                                          tier: int | None) -> None:
    devices = [device_for(p.id, DEFAULT_GAME) for p in _fleet(10)]
    w = game_workload(DEFAULT_GAME)

    def govs(cls: type) -> list:
        return [cls(dataclasses.replace(context(w, RunConfig(), None, d.refresh_hz), tier=tier))
                for d in devices]

    gc, gp = govs(compiled), govs(python)
    runs_c, runs_p = run_batch(devices, gc, 4.0, 5), run_batch(devices, gp, 4.0, 5)
    for a, b, rc, rp in zip(gc, gp, runs_c, runs_p, strict=True):
        assert vars(a) == vars(b)
        assert rc.frames == rp.frames and np.array_equal(rc.hist, rp.hist)
        np.testing.assert_array_equal(rc.timeline.power_w, rp.timeline.power_w)
        np.testing.assert_array_equal(rc.timeline.fps, rp.timeline.fps)


def test_the_compiled_sums_add_as_numpy_does() -> None:
    """The stability test's mean and coefficient of variation, to the last bit: its cv is under
    numpy's next float up and not under numpy's own."""
    from simulator import fidelity_step as fs

    rng = np.random.default_rng(0)
    for n in range(1, fs.PAIRWISE_MAX + 1):
        a = rng.lognormal(3.0, 1.0, n + 5)
        assert fs._pairwise_sum(a, 5, n) == np.sum(a[5:]), n
        if n < 3:
            continue
        v = a[5:]
        cv = float(v.std() / v.mean())
        assert fs._is_stable(a, n + 5, 1.0, n, 0.0, 2.0, 1e300, np.nextafter(cv, np.inf)), n
        assert not fs._is_stable(a, n + 5, 1.0, n, 0.0, 2.0, 1e300, cv), n


def test_the_compiled_code_is_cached_by_the_source_it_reads(tmp_path, monkeypatch) -> None:
    from simulator import jit

    for pkg in jit.SOURCES:
        (tmp_path / pkg).mkdir()
        for src in (jit.ROOT / pkg).glob("*.py"):
            (tmp_path / pkg / src.name).write_bytes(src.read_bytes())
    monkeypatch.setattr(jit, "ROOT", tmp_path)
    before = jit.fingerprint()
    assert before == jit.fingerprint()
    f = tmp_path / "governors" / "fidelity.py"
    f.write_text(f.read_text().replace("PROBE_S = 2.0", "PROBE_S = 3.0"))
    assert jit.fingerprint() != before
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nb"))
    assert jit.cache_dir() == tmp_path / "nb" / jit.fingerprint()


def test_the_compiled_code_caches_where_it_can_write_or_not_at_all(tmp_path, monkeypatch) -> None:
    """The Docker image's user has no home: the cache goes to the temporary folder, or nowhere."""
    import tempfile

    from simulator import jit

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "home-cache"))
    assert jit._chosen_dir() == str(tmp_path / "home-cache" / "fidelity" / "numba" / jit.fingerprint())
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "cache"))  # cannot be created, even by root
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    chosen = jit._chosen_dir()
    assert chosen is not None and chosen.startswith(str(tmp_path / "tmp"))
    assert chosen.endswith(jit.fingerprint())
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(blocker / "tmp"))
    assert jit._chosen_dir() is None
