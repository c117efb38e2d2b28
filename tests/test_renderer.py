"""The arena renderer end to end: golden images per tier, measured figures, the workload export, the CLI."""

from __future__ import annotations

import itertools
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import moderngl
import numpy as np
import pytest
from PIL import Image

from renderer.context import RendererUnavailable, describe
from tests.golden.regenerate import CAMERA, SIZE, TIME, cases, render_case

GOLDEN = Path(__file__).with_name("golden")
FIDELITY = [sys.executable, "-m", "fidelity.cli"]


def _llvmpipe(gl: moderngl.Context) -> None:
    """Golden images and the checked-in export are llvmpipe's, of the arena with CesiumMan units."""
    if "llvmpipe" not in describe(gl)["renderer"]:
        pytest.skip(f"golden figures are llvmpipe's; this context is {describe(gl)['renderer']}")
    from renderer.skinning import models

    if not models.asset_path("CesiumMan").is_file():
        pytest.skip(f"golden figures show CesiumMan units; {models.asset_path('CesiumMan')} is missing")


@pytest.mark.parametrize("stem,tier,overrides,ggx", cases(), ids=[c[0] for c in cases()])
def test_golden_image(gl: moderngl.Context, tmp_path: Path, stem: str, tier: str, overrides: dict[str, object],
                      ggx: bool) -> None:
    """Tolerance: llvmpipe is deterministic for one Mesa/LLVM build; 99.5 % of channel values within 2
    levels (of 255) and a mean difference under 0.5 absorb rounding differences between builds (fp16
    mediump, polynomial exp2/log2) while any change to a technique moves far more pixels than that."""
    _llvmpipe(gl)
    img = render_case(gl, tier, overrides, ggx)
    ref = np.asarray(Image.open(GOLDEN / f"{stem}.png").convert("RGB"))
    assert img.shape == ref.shape == (SIZE[1], SIZE[0], 3)
    diff = np.abs(img.astype(int) - ref.astype(int))
    within = float((diff <= 2).mean())
    if within < 0.995 or diff.mean() > 0.5:
        Image.fromarray(np.clip(diff * 16, 0, 255).astype(np.uint8)).save(tmp_path / f"{stem}-diff.png")
        Image.fromarray(img).save(tmp_path / f"{stem}-actual.png")
        pytest.fail(f"{stem}: {within:.4%} of values within 2 levels, mean diff {diff.mean():.3f}; "
                    f"see {tmp_path} (regenerate with tests/golden/regenerate.py if intended)")


def test_tiers_differ_from_each_other_visibly(gl: moderngl.Context) -> None:
    frames = {stem: render_case(gl, t, o, g) for stem, t, o, g in cases()}
    names = list(frames)
    for a, b in itertools.pairwise(names):
        assert np.abs(frames[a].astype(int) - frames[b].astype(int)).mean() > 0.5, (a, b)


def test_frame_figures_are_measured(gl: moderngl.Context) -> None:
    from renderer.arena_renderer import ArenaRenderer
    from renderer.tiers import get_tier

    r = ArenaRenderer(gl, get_tier("ultra"), (320, 180))
    try:
        f = r.render(TIME, CAMERA)
    finally:
        r.release()
    by = {p.name: p for p in f.passes}
    assert list(by) == ["shadow", "units", "props", "floor", "vfx"]
    assert by["units"].instances == 40 and by["units"].draw_calls == 1
    assert by["shadow"].target == "fixed" and by["shadow"].target_pixels == 2048 ** 2
    # occlusion queries: the battle view is mostly floor, units and props cover a little of it
    assert 0.5 < by["floor"].coverage < 1.0 and 0 < by["units"].coverage < 0.2
    assert by["shadow"].fragments > 0 and by["vfx"].fragments > 0
    # primitives from the query = triangles submitted: 40 skinned units, one instanced draw
    assert by["units"].primitives == r.unit_triangles * 40 and by["shadow"].primitives == r.unit_triangles * 40
    # the frame uploads per-instance data (one vec4 per unit), the tile masks and the effects, no mesh
    assert f.bytes_uploaded < 2048
    assert by["floor"].tex_per_fragment >= 6  # albedo, material, lightmap, shadow, env, light mask
    assert 0.5 < by["floor"].fp16_fraction < 1.0  # colour math is mediump, positions highp
    assert f.lights_per_tile > 0
    doc = f.to_dict()
    assert doc["totals"]["draw_calls"] == 5  # type: ignore[index]


def test_lower_tiers_cost_less_per_fragment_and_look_further_from_ultra() -> None:
    from simulator.workload import game_workload

    w = game_workload()
    floor = [next(p for p in t.passes if p.name == "floor") for t in w.tiers]
    alu = [p.alu_flops for p in floor]
    assert alu[0] < alu[1] < alu[2] < alu[3]  # ultra differs from high only in scale and map size
    assert [t.quality for t in w.tiers] == sorted(t.quality for t in w.tiers) and w.tiers[-1].quality == 1.0
    shadow = [next((p.fixed_pixels for p in t.passes if p.name == "shadow"), 0) for t in w.tiers]
    assert shadow == sorted(shadow)


def test_checked_in_workload_export_is_fresh(gl: moderngl.Context, tmp_path: Path) -> None:
    """Re-measure and compare with contracts/data/arena_workload.toml: stale after any change to the
    shaders, the scene or the tiers until `fidelity workload export` is run again."""
    _llvmpipe(gl)
    from renderer.workload_export import EXPORT_SIZE, WORKLOAD_FILE, export

    fresh = export(gl, tmp_path / "w.toml", EXPORT_SIZE)
    with WORKLOAD_FILE.open("rb") as fh:
        stored = tomllib.load(fh)
    hint = "contracts/data/arena_workload.toml is stale: run `fidelity workload export`"
    assert [t["name"] for t in stored["tiers"]] == [t["name"] for t in fresh["tiers"]], hint  # type: ignore[index]
    with (tmp_path / "w.toml").open("rb") as fh:
        written = tomllib.load(fh)  # the file as the simulator reads it, beside the stored one
    assert written["tiers"] == json.loads(json.dumps(fresh["tiers"]))
    # the Mesa build that measured it may differ from this one (a patch release) without the figures
    # moving: the provenance is compared but for the renderer's own version string
    for doc in (stored, written):
        doc["provenance"] = re.sub(r"on .* at (\d+x\d+) output", r"on <GL_RENDERER> at \1 output",
                                   doc["provenance"], count=1)
    _same_export(stored, written, hint)


# how far a re-measured figure may move and still be the stored one: the file rounds to 4-5 digits,
# and occlusion-query coverage and SSIM move a little with the rasterizer's threads
_EXPORT_TOLERANCE = {"coverage": {"rel": 0.01, "abs": 1e-4}, "quality": {"rel": 0, "abs": 2e-3},
                     "fp16_fraction": {"rel": 0, "abs": 1e-3}}


def _same_export(stored: object, fresh: object, hint: str, where: str = "") -> None:
    """Every field of the export, at every level: the same keys, the same strings, numbers within
    their tolerance (the DRAM `bytes` term and `fp16_fraction` included)."""
    if isinstance(stored, dict) and isinstance(fresh, dict):
        assert sorted(stored) == sorted(fresh), (hint, where, sorted(set(stored) ^ set(fresh)))
        for key in stored:
            _same_export(stored[key], fresh[key], hint, f"{where}.{key}")
    elif isinstance(stored, list) and isinstance(fresh, list):
        assert len(stored) == len(fresh), (hint, where)
        for i, (s, f) in enumerate(zip(stored, fresh, strict=True)):
            name = f"[{s['name']}]" if isinstance(s, dict) and "name" in s else f"[{i}]"
            _same_export(s, f, hint, where + name)
    elif isinstance(stored, int | float) and not isinstance(stored, bool) and isinstance(fresh, int | float):
        tol = _EXPORT_TOLERANCE.get(where.rsplit(".", 1)[-1], {"rel": 1e-3, "abs": 0.05})
        assert stored == pytest.approx(fresh, **tol), (hint, where, stored, fresh)
    else:
        assert stored == fresh, (hint, where, stored, fresh)


def test_simulator_reads_the_export() -> None:
    from renderer.workload_export import WORKLOAD_FILE
    from simulator.workload import game_workload, game_workload_path

    assert game_workload_path().resolve() == WORKLOAD_FILE.resolve()
    w = game_workload()
    assert "measured by `fidelity workload export`" in w.provenance
    assert [t.name for t in w.tiers] == ["very-low", "low", "medium", "high", "ultra"]


def test_render_times_the_gpu_work_apart_from_the_read_back(gl: moderngl.Context) -> None:
    """`render` printed one wall time per frame that included the read-back and the PIL upsample; the
    frame now carries its GPU time (a GL_TIME_ELAPSED query around its passes and resolve) and the
    read-back's wall time separately, and a frame without read-back has none."""
    from renderer.arena_renderer import ArenaRenderer
    from renderer.tiers import get_tier

    r = ArenaRenderer(gl, get_tier("low"), (320, 180))  # render scale 0.6: the upsample runs too
    try:
        frame, timing = r.render_timed(2, 1.0)
        bare = r.render(1.0, read_back=False)
    finally:
        r.release()
    assert timing.frames == 2 and timing.gpu_ms is not None and timing.gpu_ms > 0
    assert timing.readback_ms > 0 and frame.readback_ms > 0 and frame.gpu_ms is not None
    assert bare.readback_ms == 0.0 and bare.gpu_ms is not None and bare.gpu_ms > 0
    assert frame.to_dict()["gpu_ms"] == round(frame.gpu_ms, 3)


class _LoggedQuery:
    """A real query that logs when it is opened, closed and read (a read waits for the GPU)."""

    def __init__(self, query: moderngl.Query, name: str, log: list[tuple[str, str]]) -> None:
        self._q, self._name, self._log = query, name, log

    def __enter__(self) -> _LoggedQuery:
        self._log.append(("open", self._name))
        self._q.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._q.__exit__(*exc)
        self._log.append(("close", self._name))

    def _read(self, what: str) -> int:
        self._log.append(("read", self._name))
        return int(getattr(self._q, what))

    samples = property(lambda self: self._read("samples"))
    primitives = property(lambda self: self._read("primitives"))
    elapsed = property(lambda self: self._read("elapsed"))


@pytest.mark.parametrize("tier", ["low", "ultra"])
def test_no_query_is_read_while_the_frame_timer_runs(gl: moderngl.Context, monkeypatch: pytest.MonkeyPatch,
                                                     tier: str) -> None:
    """Every pass read its fragments and primitives right after its draw, inside the frame's timer: each
    read stalled the CPU on the GPU, so the GPU time included a round trip per pass (on llvmpipe, low at
    640x360: 24.4 ms of 'GPU time' against 0.67 without the reads). Now no query result is read until
    the timer has closed, and the passes' figures are the same as before."""
    from renderer.arena_renderer import ArenaRenderer
    from renderer.tiers import get_tier

    log: list[tuple[str, str]] = []
    query, timer = ArenaRenderer._query, ArenaRenderer._timer
    monkeypatch.setattr(ArenaRenderer, "_query", lambda self, name: _LoggedQuery(query(self, name), name, log))
    monkeypatch.setattr(ArenaRenderer, "_timer", lambda self: _LoggedQuery(timer(self), "frame", log))
    r = ArenaRenderer(gl, get_tier(tier), (160, 90))
    try:
        frame = r.render(TIME, CAMERA, read_back=False)
    finally:
        r.release()
    passes = [p.name for p in frame.passes]
    assert ("open", "frame") in log and ("close", "frame") in log
    opened, closed = log.index(("open", "frame")), log.index(("close", "frame"))
    inside = log[opened + 1 : closed]
    assert [n for e, n in inside if e == "open"] == passes  # every pass is drawn inside the timer
    assert [e for e in inside if e[0] == "read"] == []
    assert {n for e, n in log[closed:] if e == "read"} == {*passes, "frame"}
    assert all(p.fragments > 0 and p.primitives > 0 for p in frame.passes)


def test_missing_egl_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """Beside the real context: what a machine without Mesa's EGL sees (glcontext's failure)."""
    import moderngl as mgl

    from renderer import context

    def fail(**_: object) -> None:
        raise Exception("eglGetDisplay failed (0x3000)")

    monkeypatch.setattr(mgl, "create_standalone_context", fail)
    with pytest.raises(RendererUnavailable, match="libegl1, libegl-mesa0, libgl1-mesa-dri"):
        context.create_context()


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*FIDELITY, *args], capture_output=True, text=True, timeout=300)


def test_cli_render_json_and_png(tmp_path: Path) -> None:
    out = tmp_path / "f.png"
    r = _cli("render", "--tier", "medium", "--size", "320x180", "--frames", "2", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["tier"] == "medium" and doc["render_size"] == [224, 126] and doc["output_size"] == [320, 180]
    assert [p["name"] for p in doc["passes"]] == ["shadow", "units", "props", "floor", "vfx"]
    # the frame's GPU work from the timer query, and the read-back (with the upsample) apart from it
    assert doc["frames"] == 2 and doc["gpu_ms_median"] > 0 and doc["readback_ms_median"] > 0
    assert doc["wall_ms_median"] > 0 and "ms_per_frame_median" not in doc
    assert Image.open(out).size == (320, 180)
    # pictures that show the shared CC-BY character keep its credit (ATTRIBUTION.md)
    from renderer.skinning import models

    credit = Image.open(out).text.get("Credit", "")  # type: ignore[attr-defined]
    assert doc["unit_model"] == ("CesiumMan" if models.asset_path("CesiumMan").is_file() else doc["unit_model"])
    assert credit.startswith("CesiumMan") == (doc["unit_model"] == "CesiumMan")
    tiers = json.loads(_cli("tiers", "--json").stdout)
    assert [t["name"] for t in tiers][-1] == "ultra" and tiers[-1]["defines"]["POINT_LIGHTS"] == 4


def test_cli_contact_sheet(tmp_path: Path) -> None:
    out = tmp_path / "sheet.png"
    r = _cli("render", "--contact-sheet", str(out), "--size", "160x90", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert Image.open(out).size == tuple(info["size"])
    q = info["ssim_vs_ultra"]
    assert q["ultra"] == 1.0 and min(q.values()) == q["very-low"]
    assert "ultra@glint" in info["crops"]  # the one view that holds the floor's sun highlight


@pytest.mark.parametrize("args,needle", [
    (("render", "--tier", "epic"), "unknown tier 'epic'"),
    (("render", "--size", "0x100"), "each side must be"),
    (("render", "--size", "100000x100000"), "each side must be"),
    (("render", "--size", "big"), "expected WIDTHxHEIGHT"),
    (("render", "--out", "/nonexistent-dir/f.png"), "does not exist"),
    (("render", "--out", "frame.jpg"), "expected a .png"),
    (("render", "--camera", "drone"), "unknown camera"),
    (("render", "--frames", "0"), "--frames"),
    (("workload", "export", "--out", "/nonexistent-dir/w.toml"), "not writable"),
    # frames scored by SSIM need more than its cropped border (a traceback after rendering, before)
    (("render", "--size", "16x8", "--contact-sheet", "sheet.png"), "each side must be over 10 px"),
    (("render", "--size", "16x8", "--compare"), "each side must be over 10 px"),
    (("workload", "export", "--size", "16x8", "--out", "w.toml"), "each side must be over 10 px"),
])
def test_cli_bad_input_is_a_usage_error(args: tuple[str, ...], needle: str) -> None:
    r = _cli(*args)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_technique_comparisons(gl: moderngl.Context) -> None:
    """The measured trade-offs the README reports, as bounds: Blinn-Phong is close to GGX for less
    compiled ALU (with Fresnel, the (1.04 - r) factor and the lobe's argument shared, only the lobes
    differ: one pow against D and the visibility's two square roots); of the paths without sRGB
    hardware, the exact curves in the shader are closest to true sRGB, then gamma 2.0 with its sqrt
    encode (the default, the exact inverse of c*c), then the talk's pow 1/2.2, and gamma space is
    furthest."""
    from renderer.comparisons import blinn_phong_vs_ggx, gamma_vs_srgb

    bp = blinn_phong_vs_ggx(gl, (320, 180))
    assert bp.psnr_db > 40 and bp.ssim > 0.99 and bp.detail["alu_ratio"] < 1.0
    g = {c.name: c for c in gamma_vs_srgb(gl, (320, 180))}
    hw = {name.split(" ")[0]: c.psnr_db for name, c in g.items() if name.endswith("vs sRGB")}
    assert hw["srgb-shader"] > hw["gamma-2.0"] > hw["gamma-2.0-pow"] > hw["gamma"]
    assert g["gamma vs sRGB"].ssim < g["gamma-2.0 vs sRGB"].ssim
    # against the exact curves in the shader (the same encoded blending), sqrt is closer than pow
    curves = "vs sRGB curves in the shader"
    assert g[f"gamma-2.0 {curves}"].psnr_db > g[f"gamma-2.0-pow {curves}"].psnr_db + 3


def test_arena_without_the_shared_assets_uses_the_generated_unit(gl: moderngl.Context, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from renderer import arena_renderer
    from renderer.arena_renderer import ArenaRenderer
    from renderer.skinning import models
    from renderer.tiers import get_tier

    monkeypatch.setenv("FIDELITY_ASSETS", str(tmp_path))
    arena_renderer._crowd_setup.cache_clear()
    try:
        r = ArenaRenderer(gl, get_tier("medium"), (160, 90))
        try:
            f = r.render(1.0, "close")
        finally:
            r.release()
        unit = models.resolve("unit")
        assert r.skinned is not None and r.skinned.model.name == unit.name
        units = next(p for p in f.passes if p.name == "units")
        assert units.primitives == unit.mesh.indices.shape[0] // 3 * 40 and units.fragments > 0
        assert gl.error == "GL_NO_ERROR"
    finally:
        arena_renderer._crowd_setup.cache_clear()
