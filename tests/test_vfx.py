"""Flipbook VFX: the motion-vector encoding, the methods against known motion and the real source, the
GLSL shader against the CPU reference on a real EGL context, bad input, determinism, and the CLI."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from renderer.image_metrics import psnr, ssim
from renderer.vfx import bake, cli, compare, interpolate
from renderer.vfx.interpolate import METHODS, Method
from renderer.vfx.source import SwirlSource


@pytest.fixture(scope="module")
def small_book() -> bake.Flipbook:
    return bake.bake(frames=5, size=32, seed=3)


# -- (a) the encoding ---------------------------------------------------------------------------
def test_decoded_sheet_recovers_the_baked_flow_within_the_8bit_bound(
    tmp_path: Path, small_book: bake.Flipbook
) -> None:
    # Bound (bake.py): per component |decoded - d| <= B * S / 255 <= (m + S/255) / 255, m = max|d| of the texel
    bake.write(small_book, tmp_path)
    book = bake.load(tmp_path)  # through the PNGs, as a renderer gets them
    meta = book.meta
    src = SwirlSource(seed=3, size=32)
    worst, plain = 0.0, meta.mv_scale / 255.0
    for k in range(meta.frames):
        t = meta.frame_time(k)
        flow = src.displacement(t, t + meta.duration_s / (meta.frames - 1))
        enc = book.motion_frame(k)
        err = np.abs(book.decoded_motion(k) - flow)
        bound = bake.quantisation_bound(enc, meta.mv_scale)[..., None]
        assert np.all(err <= bound * (1 + 1e-9) + 1e-12)
        m = np.abs(flow).max(axis=-1, keepdims=True)
        assert np.all(bound <= (m + meta.mv_scale / 255.0) / 255.0 + 1e-12)
        worst = max(worst, float((err / plain).max()))
    assert worst <= 1.0  # never worse than one global 8-bit scale, and B makes short vectors finer:
    bounds = bake.quantisation_bound(book.motion[..., :3], meta.mv_scale)
    assert float(np.median(bounds)) < 0.8 * plain


def test_encoding_round_trip_on_random_vectors() -> None:
    rng = np.random.default_rng(7)
    d = rng.normal(0.0, 0.01, (64, 64, 2)) * rng.uniform(0.0, 1.0, (64, 64, 1)) ** 3
    s = float(np.abs(d).max())
    enc = bake.encode_motion(d, s)
    err = np.abs(bake.decode_motion(enc, s) - d)
    assert np.all(err <= bake.quantisation_bound(enc, s)[..., None] * (1 + 1e-9) + 1e-15)
    assert np.all(bake.decode_motion(bake.encode_motion(np.zeros((2, 2, 2)), s), s) == 0.0)


# -- (b) a known translation ------------------------------------------------------------------------
def _translation_book(size: int, step: tuple[int, int]) -> tuple[bake.Flipbook, np.ndarray]:
    rng = np.random.default_rng(11)
    pattern = gaussian_filter(rng.random((size, size)), 1.0, mode="wrap")
    pattern = (pattern - pattern.min()) / np.ptp(pattern)
    tint = np.array([0.9, 0.55, 0.25])
    rgba = np.concatenate([pattern[..., None] * tint, pattern[..., None]], axis=-1)
    dx, dy = step
    frames = np.stack([np.roll(rgba, (k * dy, k * dx), axis=(0, 1)) for k in range(3)])
    disp = np.broadcast_to(np.array([dx, dy], float) / size, (3, size, size, 2)).copy()
    return bake.assemble(frames, disp, source="translation"), rgba


def test_translation_is_reconstructed_by_motion_vectors_and_blurred_by_crossfade() -> None:
    size, (dx, dy) = 64, (4, -4)  # 4 px a frame: the offsets b = 1/4, 1/2, 3/4 land on whole pixels
    book, rgba = _translation_book(size, (dx, dy))
    inner = (slice(8, -8), slice(8, -8), slice(None))  # clamped reads at the cell edges miss wrapped content
    got: dict[Method, tuple[float, float]] = {}
    for method in METHODS:
        outs, truths = [], []
        for b in (0.25, 0.5, 0.75):
            truths.append(np.roll(rgba, (round(b * dy), round(b * dx)), axis=(0, 1))[inner])
            outs.append(interpolate.render(book, b / 2, method)[inner])  # 3 frames: phase b / 2 is frame 0 + b
        o, t = np.stack(outs), np.stack(truths)
        got[method] = (psnr(o, t, data_range=1.0),
                       float(np.mean([ssim(a, c, data_range=1.0) for a, c in zip(o, t, strict=True)])))
    print("translation, PSNR dB / SSIM:", {m: (round(p, 2), round(q, 3)) for m, (p, q) in got.items()})
    # measured: symmetric 58.9 dB / SSIM 1.000 (8-bit colour is the only error), cross-fade 19.0 / 0.34 (a
    # double image), the talk's one-sided steps 23.1 / 0.76 (exact next-frame read, stale current read),
    # step 16.6 / 0.19
    assert got["mv_symmetric"][0] > 50.0 and got["mv_symmetric"][1] > 0.999
    assert got["crossfade"][0] < 24.0 and got["crossfade"][1] < 0.8
    assert got["mv"][0] > got["crossfade"][0] + 2.0 and got["mv"][1] > got["crossfade"][1] + 0.05
    assert got["step"][0] < got["crossfade"][0]


# -- (c) the real source ----------------------------------------------------------------------------
def test_motion_vectors_beat_crossfade_on_the_source() -> None:
    c = compare.compare(frames=16, size=128, seed=0, match=False)
    print("\n" + compare.format_table(c))
    sym_db, sym_ssim = c.margin("mv_symmetric")
    talk_db, talk_ssim = c.margin("mv")
    # measured at 16 frames of 128 px, seed 0: symmetric +9.55 dB, SSIM +0.023 (seeds 0-4: +7.9..+10.4 dB,
    # +0.019..+0.047); the talk's one-sided steps -0.49 dB, SSIM +0.0033 (seeds 0-4: -0.97..+0.91 dB,
    # +0.0007..+0.017): its stale current-frame read is a first-order error a cross-fade does not make
    assert sym_db > 6.0 and sym_ssim > 0.012
    assert talk_ssim > 0.0 and talk_db > -1.5
    for m in ("crossfade", "mv", "mv_symmetric"):
        assert c.scores[m].psnr_db > c.scores["step"].psnr_db + 6.0


def test_crossfade_frames_to_match_and_memory() -> None:
    c = compare.compare(frames=8, size=64, seed=1)
    doc = compare.to_json(c)
    print("frames to match:", json.dumps(doc["crossfade_frames_to_match"]))
    curve = [s.psnr_db for s in c.crossfade_curve.values()]
    assert curve == sorted(curve)  # more frames, better cross-fade
    for m, k in c.frames_to_match.items():
        if k is not None:
            assert k > 8 and c.crossfade_curve[k].reaches(c.scores[m])
            assert doc["crossfade_frames_to_match"][m]["texture_bytes"] == compare.sheet_bytes(k, 64)
    assert doc["texture_bytes"]["mv"] == 2 * doc["texture_bytes"]["crossfade"] == 2 * 3 * 3 * 64 * 64 * 4


# -- (d) the GLSL shader on a real EGL context ------------------------------------------------------
VERTEX = """#version 300 es
in highp vec2 pos;
out highp vec2 v_uv;
void main() { v_uv = pos * 0.5 + 0.5; gl_Position = vec4(pos, 0.0, 1.0); }
"""
FRAGMENT_MAIN = """
uniform mediump sampler2D colorSheet;
uniform mediump sampler2D motionSheet;
uniform highp float phase;
uniform highp vec2 grid;
uniform highp float frames;
uniform highp float mvScale;
in highp vec2 v_uv;
out mediump vec4 fragColor;
void main() { fragColor = flipbookSample(colorSheet, motionSheet, v_uv, phase, grid, frames, mvScale); }
"""


def test_shader_matches_the_cpu_reference(gl: Any, small_book: bake.Flipbook) -> None:
    # Tolerance: 3/255 max, 0.5/255 mean per channel. GPUs filter with 8-bit sub-texel weights (llvmpipe
    # measured 1.5/255 max, 0.14/255 mean when reads fall between texels; 0.1/255 on texel centres).
    book, meta = small_book, small_book.meta
    src = interpolate.SHADER_PATH.read_text()
    assert not any(line.startswith("#version") for line in src.splitlines())  # the includer adds it
    w, h = meta.sheet_px
    color = gl.texture((w, h), 4, book.color.tobytes())
    motion = gl.texture((w, h), 3, book.motion.tobytes())
    for tex in (color, motion):
        tex.repeat_x = tex.repeat_y = False
    quad = gl.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], "f4").tobytes())
    # framebuffers live as long as the context: deleting the bound one breaks the next one's creation
    fbos = {n: gl.framebuffer([gl.texture((n, n), 4, dtype="f4")]) for n in (meta.size, 45)}
    worst: dict[str, float] = {}
    for method in ("crossfade", "mv", "mv_symmetric", "step"):
        head = "#version 300 es\nprecision mediump float;\n" + interpolate.shader_defines(method)
        fs = head + src + FRAGMENT_MAIN
        prog = gl.program(vertex_shader=VERTEX, fragment_shader=fs)
        vao = gl.vertex_array(prog, [(quad, "2f", "pos")])
        prog["colorSheet"], prog["grid"], prog["frames"] = 0, (meta.cols, meta.rows), meta.frames
        if method.startswith("mv"):
            prog["motionSheet"], prog["mvScale"] = 1, meta.mv_scale
        color.use(0)
        motion.use(1)
        for out_size, fbo in fbos.items():  # reads on texel centres, and between texels
            for phase in (0.0, 0.13, 0.5, 0.77, 1.0):
                prog["phase"] = phase
                fbo.use()
                fbo.clear()
                vao.render(5)  # TRIANGLE_STRIP
                gpu = np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(out_size, out_size, 4)
                err = np.abs(gpu - interpolate.render(book, phase, method, out_size))
                assert err.max() <= 3 / 255 and err.mean() <= 0.5 / 255, (method, out_size, phase)
                worst[method] = max(worst.get(method, 0.0), float(err.max()) * 255)
        assert gl.error == "GL_NO_ERROR"
    print("shader vs CPU, worst |diff| in 1/255:", {m: round(v, 2) for m, v in worst.items()})


# -- (e) bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("frames", "size", "needle"),
    [(1, 64, "frames"), (0, 64, "frames"), (16, 100, "power of two"), (16, 4, "power of two")],
)
def test_bad_parameters_are_clear_errors(frames: int, size: int, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        bake.bake(frames, size)
    with pytest.raises(cli.UsageError, match=needle):
        _run(["vfx", "bake", "--frames", str(frames), "--size", str(size), "--out", "/nonexistent-never-made"])


def test_unreadable_missing_and_mismatched_sheets(tmp_path: Path, small_book: bake.Flipbook) -> None:
    with pytest.raises(bake.SheetError, match="not found"):
        bake.load(tmp_path / "nothing")
    bake.write(small_book, tmp_path)
    (tmp_path / bake.COLOR_NAME).write_bytes(b"not a png")
    with pytest.raises(bake.SheetError, match="cannot read"):
        bake.load(tmp_path)
    with pytest.raises(cli.UsageError, match="cannot read"):
        _run(["vfx", "compare", "--sheet", str(tmp_path)])
    bake.write(small_book, tmp_path)
    meta = json.loads((tmp_path / bake.META_NAME).read_text())
    (tmp_path / bake.META_NAME).write_text(json.dumps({**meta, "size": 64}))
    with pytest.raises(bake.SheetError, match="metadata says"):
        bake.load(tmp_path)
    (tmp_path / bake.META_NAME).write_text("{")
    with pytest.raises(bake.SheetError, match="unreadable metadata"):
        bake.load(tmp_path)
    bake.write(small_book, tmp_path)
    (tmp_path / bake.MOTION_NAME).unlink()
    with pytest.raises(bake.SheetError, match=r"motion\.png not found"):
        bake.load(tmp_path)


def test_unwritable_out_is_a_usage_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(cli.UsageError, match="--out"):
        _run(["vfx", "bake", "--frames", "2", "--size", "8", "--out", str(blocker / "sub")])
    with pytest.raises(cli.UsageError, match="--out"):
        _run(["vfx", "compare", "--out", str(blocker / "strip.png")])
    with pytest.raises(cli.UsageError, match="PNG"):
        _run(["vfx", "compare", "--out", str(tmp_path / "strip.jpg")])


# -- (f) determinism --------------------------------------------------------------------------------
def test_same_seed_same_sheets(small_book: bake.Flipbook) -> None:
    again = bake.bake(frames=5, size=32, seed=3)
    assert np.array_equal(again.color, small_book.color) and np.array_equal(again.motion, small_book.motion)
    assert again.meta == small_book.meta
    other = bake.bake(frames=5, size=32, seed=4)
    assert not np.array_equal(other.color, small_book.color)


# -- (g) the CLI through argparse -------------------------------------------------------------------
def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="fidelity")
    cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_cli_bake_then_compare_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sheets"
    assert _run(["vfx", "bake", "--frames", "6", "--size", "32", "--seed", "5", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["color.png", "flipbook.json", "motion.png"]
    meta = json.loads((out / "flipbook.json").read_text())
    assert (meta["frames"], meta["size"], meta["seed"], meta["sheet_px"]) == (6, 32, 5, [96, 64])
    capsys.readouterr()
    strip = tmp_path / "strip.png"
    assert _run(["vfx", "compare", "--sheet", str(out), "--json", "--out", str(strip)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["methods"]) == set(METHODS) and doc["frames"] == 6 and doc["seed"] == 5
    assert doc["methods"]["mv_symmetric"]["psnr_db"] > doc["methods"]["crossfade"]["psnr_db"]
    assert strip.stat().st_size > 0
    assert _run(["vfx", "compare", "--frames", "4", "--size", "16"]) == 0
    assert "cross-fade" in capsys.readouterr().out


def test_phase_maps_to_frames() -> None:
    assert interpolate.frame_and_blend(0.0, 16) == (0, 0.0)
    assert interpolate.frame_and_blend(1.0, 16) == (14, 1.0)
    f, b = interpolate.frame_and_blend(0.5, 16)
    assert (f, round(b, 9)) == (7, 0.5)
    assert interpolate.frame_and_blend(2.0, 3) == (1, 1.0)
