"""Onscreen presentation (simulator.present): vsync, double and triple buffering and composition, on
hand-made cases whose answers follow from the definitions; the same model through `fidelity predict
--onscreen` (a real process) and the simulator's frame loop."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from device_profiles import get_profile
from governors import REGISTRY
from simulator.cost_model import benchmark_fps
from simulator.engine import run_batch
from simulator.present import (
    COMPOSE_BYTES_PER_PIXEL,
    Display,
    Presentation,
    benchmark_onscreen,
    composition_ms,
    intervals,
    steady_fps,
)
from simulator.run import context, device_for, params
from simulator.workload import game_workload, reference_workloads

FIDELITY = str(Path(sys.executable).with_name("fidelity"))
HD = (1920, 1080)


def _shown(work: list[float] | np.ndarray, vsync: float, gap: float) -> np.ndarray:
    """Oracle: frame by frame. The GPU starts a frame when it is free and a buffer is (the one used
    three frames back, freed when the frame two back reaches the screen); a frame is shown at the
    first vsync after it is done, one vsync (or the cap's gap) after the previous one at least."""
    shown: list[float] = []
    done = 0.0
    for i, w in enumerate(work):
        start = max(done, shown[i - 2] if i >= 2 else 0.0)
        done = start + w
        ready = np.ceil(done / vsync - 1e-9) * vsync
        shown.append(max(ready, (shown[-1] if shown else 0.0) + gap))
    return np.diff(np.r_[0.0, shown])


@pytest.mark.parametrize(("gpu_ms", "hz", "double", "triple"), [
    (17.0, 60, 30.0, 1000 / 17),  # the case: 30 double buffered, near 58 triple
    (10.0, 60, 60.0, 60.0),  # faster than the display: the refresh rate either way
    (16.0, 60, 60.0, 60.0),
    (25.0, 60, 30.0, 40.0),
    (40.0, 60, 20.0, 25.0),  # three vsyncs a frame double buffered; the GPU's own rate triple
    (17.0, 120, 40.0, 1000 / 17),  # 120 Hz: three 8.3 ms vsyncs
    (5.0, 120, 120.0, 120.0),
])
def test_steady_frame_times_on_a_display(gpu_ms: float, hz: int, double: float, triple: float) -> None:
    d = Display(HD, hz, "double", "overlay")
    t = dataclasses.replace(d, buffering="triple")
    assert steady_fps(gpu_ms, d) == pytest.approx(double, abs=0.01)
    assert steady_fps(gpu_ms, t) == pytest.approx(triple, rel=0.005)
    assert steady_fps(gpu_ms, d) <= steady_fps(gpu_ms, t) <= min(hz, 1000 / gpu_ms) + 1e-9


def test_a_frame_cap_holds_on_both_swap_chains() -> None:
    for buffering in ("double", "triple"):
        d = Display(HD, 60, buffering, "overlay")  # type: ignore[arg-type]
        assert steady_fps(17.0, d, budget_ms=1000 / 30) == pytest.approx(30.0, abs=0.01)
        assert steady_fps(10.0, d, budget_ms=1000 / 30) == pytest.approx(30.0, abs=0.01)
    # a frame longer than its budget: double buffering drops to the next whole vsync count
    assert steady_fps(40.0, Display(HD, 60, "double"), budget_ms=1000 / 30) == pytest.approx(20.0, abs=0.01)
    assert steady_fps(40.0, Display(HD, 60, "triple"), budget_ms=1000 / 30) == pytest.approx(25.0, rel=0.005)


def test_every_frame_is_shown_on_a_vsync() -> None:
    work = 17.0 * np.exp(0.1 * np.random.default_rng(1).standard_normal(400))
    for buffering in ("double", "triple"):
        iv = intervals(work, 1000 / 60, 0.0, buffering)  # type: ignore[arg-type]
        k = iv / (1000 / 60)
        assert np.allclose(k, np.round(k), atol=1e-6) and k.min() >= 1 - 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_triple_buffering_matches_the_frame_by_frame_oracle(seed: int) -> None:
    """The vectorised form (running maxima, iterated) against the loop, with noise, spikes, caps
    and several devices' sequences laid end to end."""
    rng = np.random.default_rng(seed)
    sizes = rng.integers(5, 80, size=6)
    base = rng.uniform(6.0, 45.0, size=len(sizes))
    vs = rng.choice([1000 / 60, 1000 / 90, 1000 / 120], size=len(sizes))
    cap = rng.choice([0.0, 1000 / 30, 1000 / 60], size=len(sizes))
    seg = np.repeat(np.arange(len(sizes)), sizes)
    work = base[seg] * np.exp(0.2 * rng.standard_normal(seg.size))
    work[rng.random(seg.size) < 0.05] *= 2.5
    got = intervals(work, vs[seg], cap[seg], "triple", seg)
    for i in range(len(sizes)):
        gap = max(np.ceil(cap[i] / vs[i] - 1e-9), 1.0) * vs[i]
        want = _shown(work[seg == i], vs[i], gap)
        assert np.allclose(got[seg == i], want, atol=1e-6), i


def test_composition_costs_one_read_and_one_write_of_the_display() -> None:
    p = get_profile("adreno-530")
    prm = params()
    d = Display((2560, 1440), 60, "triple", "gpu")
    want = COMPOSE_BYTES_PER_PIXEL * 2560 * 1440 / (p.bandwidth_gbs.value * 1e9 * prm.bw_util) * 1e3
    assert composition_ms(p, d, prm) == pytest.approx(want) and want > 0.5
    assert composition_ms(p, dataclasses.replace(d, composition="overlay"), prm) == 0.0
    # onscreen at 1080p with the overlay path and a display fast enough is the offscreen figure
    w = reference_workloads()["manhattan30"]
    fast = benchmark_onscreen(p, w, prm, Display(HD, 1000, "triple", "overlay"))
    assert fast.fps == pytest.approx(benchmark_fps(p, w, prm), rel=0.01)
    real = benchmark_onscreen(p, w, prm, Display((2560, 1440), 60, "triple", "gpu"))
    assert real.fps < fast.fps and real.composition_ms > 0


def _predict(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([FIDELITY, "predict", *args], capture_output=True, text=True, timeout=120)


def test_predict_onscreen_on_the_command_line() -> None:
    r = _predict("--device", "Adreno (TM) 420", "--benchmark", "trex", "--onscreen",
                 "--resolution", "2560x1440", "--refresh", "60", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    on = out["onscreen"]
    assert on["resolution"] == [2560, 1440] and on["refresh_hz"] == 60
    assert (on["buffering"], on["composition"]) == ("triple", "gpu")  # the stated defaults
    assert on["predicted_fps"] < out["predicted_fps"]  # more pixels than 1080p, composition, vsync
    assert on["predicted_fps"] == pytest.approx(1000 / (on["render_ms"] + on["composition_ms"]), rel=0.01)
    # beside it the naive baseline: the offscreen figure scaled by the pixels, capped at the refresh
    assert on["naive_fps"] == pytest.approx(min(60.0, out["predicted_fps"] * 1920 * 1080 / (2560 * 1440)),
                                            abs=0.02)
    double = json.loads(_predict("--device", "adreno-420", "--benchmark", "trex", "--onscreen",
                                 "--resolution", "2560x1440", "--buffering", "double", "--json").stdout)
    k = 60 / double["onscreen"]["predicted_fps"]
    assert abs(k - round(k)) < 1e-3  # whole vsyncs
    # defaults: the reference device's display
    human = _predict("--device", "adreno-420", "--benchmark", "trex", "--onscreen")
    dev = get_profile("adreno-420").device
    assert human.returncode == 0 and f"onscreen {dev.resolution[0]}x{dev.resolution[1]} at " \
        f"{dev.refresh_hz} Hz, triple buffered" in human.stdout and "naive baseline" in human.stdout


@pytest.mark.parametrize(("args", "needle"), [
    (("--refresh", "60"), "--refresh describes the display: give --onscreen too"),
    (("--onscreen", "--resolution", "12"), "--resolution '12': expected WIDTHxHEIGHT"),
    (("--onscreen", "--refresh", "0"), "--refresh 0: expected a display refresh rate"),
    (("--onscreen", "--buffering", "quad"), "invalid choice"),
])
def test_predict_onscreen_refuses_bad_input_with_one_line(args: tuple[str, ...], needle: str) -> None:
    r = _predict("--device", "adreno-420", "--benchmark", "trex", *args)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = _predict("--device", "adreno-420", "--workload", "arena", "--onscreen")
    assert r.returncode == 2 and "--onscreen presents a benchmark" in r.stderr


def _hand_made(frame_ms: float) -> object:
    """A real device whose every tier's GPU frame takes `frame_ms` at every clock, CPU negligible."""
    d = device_for("adreno-530")
    return dataclasses.replace(d, gpu_ms=np.full_like(d.gpu_ms, frame_ms),
                               cpu_ms=np.full_like(d.cpu_ms, 1.0), refresh_hz=60)


def _fps(dev: object, presentation: Presentation | None, governor: str = "fixed") -> float:
    ctx = context(game_workload("arena"), dataclasses.replace(_cfg(), governor=governor), None, 60)
    run = run_batch([dev], [REGISTRY[governor](ctx)], 1.0, 7, presentation=presentation)[0]  # type: ignore[list-item]
    return run.frames / (run.total_ms / 1000)


def _cfg():  # type: ignore[no-untyped-def]
    from simulator.run import RunConfig

    return RunConfig(workload="arena")


def test_the_frame_loop_presents_like_the_hand_made_cases() -> None:
    """The loop's frames carry 4 % noise and rare spikes, so a 17 ms frame is under one vsync about
    a third of the time; at 18.5 ms it almost never is: about 30 FPS double buffered, the GPU's own
    54 triple buffered and offscreen. Composition adds to the GPU's frame; a fast GPU is held to the
    refresh rate."""
    dev = _hand_made(18.5)
    off = _fps(dev, None)
    double = _fps(dev, Presentation("double", (0.0,)))
    triple = _fps(dev, Presentation("triple", (0.0,)))
    assert off == pytest.approx(1000 / 18.5, rel=0.02)
    assert 29.0 <= double <= 30.5  # (each 1 s tick starts on a vsync: a little over)
    assert triple == pytest.approx(1000 / 18.5, rel=0.03)
    noisy = _hand_made(17.0)  # the case with the noise: double buffering mixes 1 and 2 vsyncs
    assert 30.0 < _fps(noisy, Presentation("double", (0.0,))) < 40.0
    assert _fps(noisy, Presentation("triple", (0.0,))) == pytest.approx(1000 / 17, rel=0.03)
    composed = _fps(dev, Presentation("triple", (3.0,)))
    assert composed == pytest.approx(1000 / 21.5, rel=0.03)
    fast = _hand_made(8.0)
    assert _fps(fast, None) > 100 and _fps(fast, Presentation("triple", (0.0,))) == pytest.approx(60, rel=0.01)


def test_simulate_onscreen_on_the_command_line() -> None:
    """`fidelity simulate --onscreen`: a real process; never above the display's refresh, the same
    seed the same numbers, and double buffering no faster than triple."""
    def sim(*extra: str) -> dict[str, object]:
        r = subprocess.run([FIDELITY, "simulate", "--device", "adreno-540", "--governor", "fixed",
                            "--tier", "very-low", "--minutes", "1", "--json", *extra],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)["summary"]  # type: ignore[no-any-return]

    off, triple, again = sim(), sim("--onscreen"), sim("--onscreen")
    double = sim("--onscreen", "--buffering", "double")
    assert triple == again
    hz = get_profile("adreno-540").device.refresh_hz
    assert float(triple["avg_fps"]) <= hz + 0.5 and float(double["avg_fps"]) <= float(triple["avg_fps"]) + 0.5  # type: ignore[arg-type]
    assert float(off["avg_fps"]) > hz  # offscreen semantics without --onscreen: above the refresh  # type: ignore[arg-type]
