"""GPU skinning from baked animation textures: loader, reference, bake, accuracy, GPU read-back, CLI.

Accuracy bounds are fractions of the model's bind-pose bounding-box diagonal. The GPU tests run on the
real headless context (llvmpipe here, which filters textures with exact float weights, so the CPU
mirror reads the same values); the shared-asset tests run wherever the assets exist, as in CI.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import moderngl
import numpy as np
import pygltflib
import pytest

from renderer.skinning import accuracy, bake, cli, dualquat, gltf, gpu, mirror, models, reference, rigs
from renderer.skinning.cpu_skinning import CpuSkinnedCrowd, skin_units

HAVE_CESIUM = models.asset_path("CesiumMan").is_file()
HAVE_RIGGED = models.asset_path("RiggedSimple").is_file()
needs_cesium = pytest.mark.skipif(not HAVE_CESIUM, reason=f"no {models.asset_path('CesiumMan')}")
needs_rigged = pytest.mark.skipif(not HAVE_RIGGED, reason=f"no {models.asset_path('RiggedSimple')}")


@pytest.fixture(scope="module")
def cesium() -> gltf.SkinnedModel:
    return models.resolve("CesiumMan")


@pytest.fixture(scope="module")
def unit() -> gltf.SkinnedModel:
    return models.resolve("unit")


@pytest.fixture(scope="module")
def chain() -> gltf.SkinnedModel:
    return models.resolve("chain")


@pytest.fixture(scope="module")
def twist() -> gltf.SkinnedModel:
    return models.resolve("twist")


def _is_llvmpipe(ctx: moderngl.Context) -> bool:
    return "llvmpipe" in str(ctx.info.get("GL_RENDERER", ""))


# -- loader -----------------------------------------------------------------------------------
@needs_cesium
def test_cesiumman_loads_with_normalised_sorted_weights(cesium: gltf.SkinnedModel) -> None:
    mesh = cesium.mesh
    assert cesium.joint_count == 19 and mesh.vertex_count == 3273 and len(cesium.clips) == 1
    clip = cesium.clips[0]
    assert {c.path for c in clip.channels} == {"translation", "rotation", "scale"}
    assert clip.duration == pytest.approx(2.0 - 1.0 / 24.0, abs=1e-4)
    np.testing.assert_allclose(mesh.weights.sum(1), 1.0, atol=1e-6)
    assert (np.diff(mesh.weights, axis=1) <= 0).all()  # strongest influence first
    assert mesh.joints.max() < 19 and mesh.indices.max() < 3273


@needs_rigged
def test_riggedsimple_has_step_and_linear_channels() -> None:
    m = models.resolve("RiggedSimple")
    assert m.joint_count == 4
    kinds = {c.interpolation for c in m.clips[0].channels}
    assert kinds == {"STEP", "LINEAR"}
    step = next(c for c in m.clips[0].channels if c.interpolation == "STEP" and c.times.size > 1)
    mid = 0.5 * (step.times[0] + step.times[1])
    np.testing.assert_allclose(reference.sample_channel(step, mid)[0], step.values[0])


def test_step_linear_and_cubicspline_sampling() -> None:
    times = np.array([0.0, 1.0])
    vals = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 6.0]])
    lin = gltf.Channel(0, "translation", "LINEAR", times, vals)
    step = gltf.Channel(0, "translation", "STEP", times, vals)
    np.testing.assert_allclose(reference.sample_channel(lin, 0.25)[0], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(reference.sample_channel(step, 0.25)[0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(reference.sample_channel(step, 1.0)[0], [2.0, 4.0, 6.0])
    np.testing.assert_allclose(reference.sample_channel(lin, 5.0)[0], [2.0, 4.0, 6.0])  # holds after the end
    # a cubic Hermite reproduces a cubic polynomial exactly when the tangents are its derivatives
    ts = np.array([0.0, 0.4, 1.5])

    def f(t: np.ndarray) -> np.ndarray:
        return np.stack([t**3 - 2 * t, 0.5 * t**2 + 1, -(t**3)], -1)

    def df(t: np.ndarray) -> np.ndarray:
        return np.stack([3 * t**2 - 2, t, -3 * t**2], -1)

    cubic = gltf.Channel(0, "translation", "CUBICSPLINE", ts, np.stack([df(ts), f(ts), df(ts)], axis=1))
    probe = np.linspace(0.0, 1.5, 17)
    np.testing.assert_allclose(reference.sample_channel(cubic, probe), f(probe), atol=1e-12)


def test_generated_rig_loads_primitives_cubicspline_and_renormalises(chain: gltf.SkinnedModel) -> None:
    assert len(chain.primitives) == 2 and [c.name for c in chain.clips] == ["bend", "wave"]
    mesh = chain.mesh
    n0 = chain.primitives[0].positions.shape[0]
    (f0, c0), (f1, c1) = mesh.ranges
    assert (f0, f1, c0 + c1) == (0, c0, mesh.indices.size)
    assert mesh.indices[:c0].max() < n0 <= mesh.indices[f1:].min()
    # the second primitive's weights were written x 1.7 on purpose
    assert chain.renormalised == chain.primitives[1].positions.shape[0]
    np.testing.assert_allclose(mesh.weights.sum(1), 1.0, atol=1e-6)
    wave = chain.clip("wave")
    tr = next(c for c in wave.channels if c.path == "translation")
    assert tr.interpolation == "CUBICSPLINE" and tr.values.shape == (3, 3, 3)
    # Hermite between keys 0 and 1 (dt 0.5) at s = 0.5: 0.125 * dt * 0.5 + 0.5 * 0.3
    assert reference.sample_channel(tr, 0.25)[0, 1] == pytest.approx(0.125 * 0.5 * 0.5 + 0.5 * 0.3, abs=1e-6)


def test_gltf_json_with_embedded_buffer_loads_like_the_glb(tmp_path: Path, unit: gltf.SkinnedModel) -> None:
    doc = pygltflib.GLTF2.load_from_bytes(rigs.export_glb(rigs.unit_rig()))
    doc.convert_buffers(pygltflib.BufferFormat.DATAURI)
    path = tmp_path / "unit.gltf"
    doc.save_json(str(path))
    m = gltf.load(path)
    np.testing.assert_array_equal(m.mesh.positions, unit.mesh.positions)
    assert [c.name for c in m.clips] == [c.name for c in unit.clips]


@pytest.mark.filterwarnings("ignore:pygltflib does not support:UserWarning")
def test_missing_skin_animation_or_file_is_a_gltf_error(tmp_path: Path) -> None:
    with pytest.raises(gltf.GltfError, match="no skin"):
        rigs.load(rigs.chain_rig(skinned=False))
    with pytest.raises(gltf.GltfError, match="no animation"):
        rigs.load(rigs.chain_rig(animated=False))
    with pytest.raises(gltf.GltfError, match="no such file"):
        gltf.load(tmp_path / "missing.glb")
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF not really")
    with pytest.raises(gltf.GltfError):
        gltf.load(bad)


# -- reference and dual quaternions ----------------------------------------------------------
def test_reference_rest_pose_is_the_bind_pose(chain: gltf.SkinnedModel, twist: gltf.SkinnedModel) -> None:
    for m in (chain, twist):
        mats = reference.joint_matrices(m, m.clips[0], 0.0)[0]
        np.testing.assert_allclose(mats, np.tile(np.eye(4), (m.joint_count, 1, 1)), atol=1e-6)
        for method in ("matrix", "dq"):
            p, _ = reference.skin(m.mesh, mats, method)
            np.testing.assert_allclose(p, m.mesh.positions, atol=1e-6)


@needs_cesium
def test_reference_cesiumman_stands_upright_and_rigid_vertices_agree(cesium: gltf.SkinnedModel) -> None:
    mats = reference.joint_matrices(cesium, cesium.clips[0], 0.5)[0]
    lbs, _ = reference.skin(cesium.mesh, mats, "matrix")
    dq, _ = reference.skin(cesium.mesh, mats, "dq")
    assert abs(lbs[:, 1].min()) < 0.05 and 1.4 < lbs[:, 1].max() < 1.6  # Z_UP node applied: Y is up
    rigid = cesium.mesh.weights[:, 0] == 1.0
    assert rigid.sum() > 100
    np.testing.assert_allclose(dq[rigid], lbs[rigid], atol=1e-9)


def test_dual_quaternion_round_trip() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rot, t = dualquat.quat_to_matrix(q), rng.normal(size=(50, 3))
    real, dual = dualquat.from_rigid(rot, t)
    r2, t2 = dualquat.to_rigid(real, dual)
    np.testing.assert_allclose(r2, rot, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    p = rng.normal(size=(50, 3))
    np.testing.assert_allclose(dualquat.transform_points(real, dual, p),
                               np.einsum("nrc,nc->nr", rot, p) + t, atol=1e-12)


def test_dq_bake_keeps_neighbouring_samples_in_one_hemisphere(twist: gltf.SkinnedModel,
                                                              unit: gltf.SkinnedModel) -> None:
    # the tip turns a full 360 degrees: converting each pose on its own flips the quaternion's sign
    b = bake.bake(twist, "dq", 15)
    raw, _, _ = dualquat.from_matrices(bake.pose_matrices(twist, b.clips))
    assert int((np.sum(raw[1:] * raw[:-1], axis=-1) < 0).sum()) > 0
    assert bake.hemisphere_violations(b) == 0
    # so the filtered real part between samples never collapses: |lerp| >= cos(step / 2)
    step = math.radians(90.0) / 15  # 90 degrees per second
    u = np.arange(b.width - 1) + 0.5
    real, _, _ = b.sample_dq(u)
    assert np.linalg.norm(real, axis=-1).min() >= math.cos(step / 2) - 1e-6
    for m in (unit, twist):
        for half in (False, True):
            assert bake.hemisphere_violations(bake.bake(m, "dq", 60, half)) == 0


def test_candy_wrapper_dq_keeps_the_radius_lbs_collapses(gl: moderngl.Context,
                                                         twist: gltf.SkinnedModel) -> None:
    mesh = twist.mesh
    ring = np.abs(mesh.positions[:, 1] - 1.0) < 1e-6  # the 0.5/0.5 ring at the twisting joint
    assert ring.sum() == 24

    def radius(p: np.ndarray) -> float:
        return float(np.linalg.norm(p[ring][:, [0, 2]], axis=1).mean() / rigs.TWIST_RADIUS)

    for deg, tau in ((90.0, 1.0), (180.0, 2.0)):
        mats = reference.joint_matrices(twist, twist.clips[0], tau)[0]
        lbs = radius(reference.skin(mesh, mats, "matrix")[0])
        dq = radius(reference.skin(mesh, mats, "dq")[0])
        assert lbs == pytest.approx(abs(math.cos(math.radians(deg) / 2)), abs=1e-6)
        assert dq == pytest.approx(1.0, abs=1e-6)  # float32 vertex positions
    # and the same on the GPU from 15/s bakes at 180 degrees
    out = {}
    for method in ("matrix", "dq"):
        b = bake.bake(twist, method, 15)
        fb = gpu.SkinFeedback(gl, mesh, b)
        out[method] = radius(fb.run(b.clips[0].u(2.0, loop=False))[0][0])
        fb.release()
    assert out["matrix"] < 1e-3 and out["dq"] == pytest.approx(1.0, abs=1e-4)


# -- accuracy ---------------------------------------------------------------------------------
def _rows(rows: list[accuracy.Row], variant: str, fmt: str) -> dict[int, accuracy.Row]:
    return {r.rate: r for r in rows if r.variant == variant and r.format == fmt}


@needs_cesium
def test_accuracy_cesiumman(cesium: gltf.SkinnedModel) -> None:
    rows = accuracy.table(cesium, samples=24, seed=0)
    print("\n" + accuracy.format_table(rows))
    assert len(rows) == 18
    dq32, mp32 = _rows(rows, "dq", "RGBA32F"), _rows(rows, "mp", "RGBA32F")
    # the bound: DQ at 15/s stays within 0.5 % RMS of the authored (LBS) pose; the rest of the gap
    # is DQ's own volume-keeping difference, which no bake removes (about 0.1 % at every rate)
    assert dq32[15].lbs_rms < 0.005
    for r in rows:
        # CesiumMan's keys are 1/24 s apart: 15/s sampling misses in-between keys, still < 1 % max, 0.1 % rms
        assert r.max < 0.01 and r.rms < 0.001, r
    for variant in ("mp", "mp-filtered", "dq"):
        by = _rows(rows, variant, "RGBA32F")
        # linear interpolation error falls with the square of the sample period: at least 2x per doubling
        assert by[60].rms < by[30].rms / 2 < by[15].rms / 4, variant
        half = _rows(rows, variant, "RGBA16F")
        # fp16 rounds each term by <= 2^-12 relative: ~4e-4 m on ~1 m values, 0.02 % of the 1.9 m diagonal
        for rate in bake.RATES:
            assert half[rate].rms <= by[rate].rms + 0.0004
    # 8-bit hardware filter weights cost at most range/512 between samples: invisible next to sampling
    for rate, row in _rows(rows, "mp-filtered", "RGBA32F").items():
        assert abs(row.rms - mp32[rate].rms) < 0.0001
    assert dq32[15].bytes * 3 == mp32[15].bytes * 2  # 2 textures against 3, same size each


@pytest.mark.parametrize("name", ["unit", "chain", "twist", "RiggedSimple"])
def test_accuracy_generated_and_small_rigs(name: str) -> None:
    if name == "RiggedSimple" and not HAVE_RIGGED:
        pytest.skip("no RiggedSimple.glb")
    rows = accuracy.table(models.resolve(name), samples=16, seed=1)
    for r in rows:
        # sampling a piecewise-linear curve at period h cuts each key's corner by up to |slope change| * h / 4
        # (the unit's knee: ~100 degrees/s change, h = 1/15 s, on a 0.45 m shin: ~0.5 % of the diagonal);
        # the chain's STEP translation becomes a 1/rate s ramp. Both shrink linearly with h.
        assert r.rms < 0.0025 and r.max < 0.01 * 15 / r.rate, r


# -- GPU against the CPU mirror of the same method -------------------------------------------
GPU_CASES = [
    ("CesiumMan", "matrix", False, False, False),
    ("CesiumMan", "matrix", True, False, False),
    ("CesiumMan", "dq", True, False, False),
    ("CesiumMan", "matrix", False, True, False),
    ("CesiumMan", "dq", True, True, False),
    ("CesiumMan", "dq", True, False, True),
    ("chain", "dq", True, False, False),  # non-uniform scale: the stretch texture
    ("unit", "matrix", False, False, True),  # two clips blended
    ("unit", "dq", True, True, True),
]


@pytest.mark.parametrize(("name", "method", "filtered", "half", "blend"), GPU_CASES)
def test_gpu_matches_cpu_to_float_precision(gl: moderngl.Context, name: str, method: str, filtered: bool,
                                            half: bool, blend: bool) -> None:
    if name == "CesiumMan" and not HAVE_CESIUM:
        pytest.skip("no CesiumMan.glb")
    m = models.resolve(name)
    b = bake.bake(m, method, 15, half)
    variant = gpu.variant_for(b, filtered=filtered, blend=blend)
    assert variant.scale == (name == "chain" and method == "dq")
    rng = np.random.default_rng(7)
    n = 40
    first, last = b.clips[0], b.clips[-1]
    u = first.u(rng.uniform(0, first.duration, n))
    u1 = last.u(rng.uniform(0, last.duration, n)) if blend else None
    w = rng.uniform(0, 1, n).astype(np.float32) if blend else None
    fb = gpu.SkinFeedback(gl, m.mesh, b, variant)
    try:
        gp, gn = fb.run(u, u1, w)
    finally:
        fb.release()
    exact_filter = _is_llvmpipe(gl)  # llvmpipe filters with float weights; GPUs round to ~8 bits
    cp, cn = mirror.skin(m.mesh, b, u, u1, w, filtered=variant.filtered,
                         filter_bits=None if exact_filter else accuracy.HARDWARE_FILTER_BITS)
    tol = 1e-5 if (exact_filter or not variant.filtered) else 2e-3
    diag = m.mesh.bbox_diagonal
    assert gl.error == "GL_NO_ERROR"
    assert np.abs(gp - cp).max() < tol * diag
    assert np.abs(gn - cn).max() < 10 * tol
    assert np.ptp(gp, axis=0).max() > 1e-3 * diag  # each instance at its own U


def test_instanced_crowd_is_one_draw_and_uploads_per_instance_data_only(gl: moderngl.Context,
                                                                         unit: gltf.SkinnedModel) -> None:
    b = bake.bake(unit, "dq", 15)
    n = 40
    rng = np.random.default_rng(5)
    inst = np.stack([rng.uniform(-6, 6, n), rng.uniform(-6, 6, n), rng.uniform(0, 6, n),
                     b.clips[0].u(rng.uniform(0, 1, n))], axis=1)
    color, depth = gl.renderbuffer((160, 90), 4), gl.depth_renderbuffer((160, 90))
    fbo = gl.framebuffer([color], depth)
    vp = np.diag([0.12, 0.2, -0.05, 1.0])
    vp[1, 3] = -0.2
    crowd = gpu.SkinnedCrowd(gl, unit.mesh, b, n)
    blended = gpu.SkinnedCrowd(gl, unit.mesh, b, n, gpu.variant_for(b, blend=True),
                               textures=crowd.textures)
    query = gl.query(primitives=True)
    try:
        fbo.use()
        gl.enable(moderngl.DEPTH_TEST)
        fbo.clear(depth=1.0)
        assert crowd.update(inst) == n * 16  # (x, z, yaw, U) per unit and nothing else
        with query:
            crowd.render(vp)
        assert query.primitives == n * unit.mesh.indices.size // 3 and crowd.draw_calls == 1
        covered = np.frombuffer(fbo.read(attachment=-1, dtype="f4"), np.float32) < 1.0
        assert 0.01 < covered.mean() < 0.9
        sent = blended.update(inst, np.stack([b.clips[1].u(rng.uniform(0, 2, n)), np.full(n, 0.5)], 1))
        blended.render(vp)
        assert sent == n * 24 < 1024
        assert gl.error == "GL_NO_ERROR"
    finally:
        gl.detect_framebuffer(0).use()
        blended.release()
        crowd.release()
        for obj in (fbo, color, depth):
            obj.release()


def test_cpu_baseline_skins_like_the_gpu_path_and_uploads_the_mesh(gl: moderngl.Context,
                                                                    unit: gltf.SkinnedModel) -> None:
    b = bake.bake(unit, "matrix", 15)
    inst = np.array([[1.0, 2.0, 0.5, 3.25], [-3.0, 0.5, 2.0, 40.5]], np.float32)
    got = skin_units(unit.mesh, b, inst).reshape(2, -1, 6)
    p, n = mirror.skin(unit.mesh, b, inst[:, 3])
    c, s = np.cos(inst[:, 2])[:, None], np.sin(inst[:, 2])[:, None]
    want_x = c * p[..., 0] + s * p[..., 2] + inst[:, 0, None]
    np.testing.assert_allclose(got[..., 0], want_x, atol=1e-5)
    np.testing.assert_allclose(got[..., 1], p[..., 1], atol=1e-5)
    np.testing.assert_allclose(got[..., 4], n[..., 1], atol=1e-5)
    crowd = CpuSkinnedCrowd(gl, unit.mesh, b, 2)
    try:
        assert crowd.update(inst) == 2 * unit.mesh.vertex_count * 24
    finally:
        crowd.release()


def test_clip_layout_u_coordinates(unit: gltf.SkinnedModel, cesium_or_unit: gltf.SkinnedModel) -> None:
    b = bake.bake(unit, "dq", 30)
    walk, idle = b.clip("walk"), b.clip("idle")
    assert (walk.start, walk.samples, idle.start, idle.samples) == (0, 31, 31, 61)
    assert float(idle.u(0.5)) == pytest.approx(31 + 15)
    assert float(idle.u(2.5)) == pytest.approx(31 + 15)  # loops
    m = cesium_or_unit
    for rate in bake.RATES:
        c = bake.bake(m, "matrix", rate).clips[0]
        # the last sample holds the clip's last pose even when the duration is not whole periods
        assert float(c.u(c.duration, loop=False)) == pytest.approx(c.start + c.samples - 1)
        t = c.sample_times()
        assert t[-1] == pytest.approx(c.duration) and np.all(np.diff(t) <= 1.0 / rate + 1e-9)


@pytest.fixture(scope="module")
def cesium_or_unit() -> gltf.SkinnedModel:
    return models.arena_unit()


# -- CLI --------------------------------------------------------------------------------------
def _run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="fidelity")
    cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


@pytest.mark.parametrize(("argv", "match"), [
    (["skin", "bake", "NoSuchModel"], "not a model name"),
    (["skin", "bake", "missing.glb"], "no such file"),
    (["skin", "bake", "unit", "--rate", "20"], "--rate"),
    (["skin", "bake", "unit", "--fps", "fast"], "--rate"),
    (["skin", "bake", "unit", "--method", "lbs"], "--method"),
    (["skin", "bake", "unit", "--model", "twist"], "two models"),
    (["skin", "bake", "unit", "--samples", "0"], "--samples"),
])
def test_cli_bad_input_is_a_usage_error(argv: list[str], match: str) -> None:
    with pytest.raises(cli.UsageError, match=match):
        _run_cli(argv)


def test_cli_out_must_be_a_writable_directory(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(cli.UsageError, match="not a directory"):
        _run_cli(["skin", "bake", "unit", "--out", str(f)])


def test_cli_bake_json_writes_textures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run_cli(["skin", "bake", "--model", "unit", "--method", "matrix", "--fps", "30",
                     "--json", "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    bk = doc["bake"]
    assert (bk["format"], bk["textures"], bk["height"]) == ("RGBA16F", 3, 9)
    assert [c["start_u"] for c in bk["clips"]] == [0, 31]
    for path in doc["files"][1:]:
        assert Path(path).stat().st_size == bk["bytes_per_texture"] == bk["width"] * 9 * 4 * 2
    assert doc["error"]["rms"] < 0.001


def test_cli_report_prints_the_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run_cli(["skin", "bake", "unit", "--report", "--samples", "8"]) == 0
    out = capsys.readouterr().out
    assert "2 textures of 47 x 9 texels" in out
    assert sum(1 for line in out.splitlines() if line.startswith("unit ")) == 18


# -- the arena's entry point ------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["dq", "matrix", "cpu"])
def test_tier_setup_builds_lit_and_shadow_passes(gl: moderngl.Context, unit: gltf.SkinnedModel,
                                                 mode: str) -> None:
    from renderer.skinning import crowd as crowds
    from renderer.tiers import get_tier

    assert crowds.setup("rigid", 15) is None
    s = crowds.setup(mode, 30, unit)
    assert s is not None and s.bake.rate == 30
    n = 6
    rng = np.random.default_rng(2)
    tints = np.tile([0.7, 0.2, 0.1, 1.0], (n, 1))
    arena_inst = np.stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(0, 6, n), np.zeros(n)], 1)
    phases = rng.uniform(0, 3, n)
    inst = s.instances(arena_inst, 0.4, phases, clip="idle")
    idle = s.bake.clip("idle")  # 2 s after the 1 s walk: texels 31..91 at 30/s
    np.testing.assert_allclose(inst[:, 3], idle.start + 30 * np.mod(0.4 + phases, 2.0), rtol=1e-6)
    np.testing.assert_array_equal(inst[:, :3], arena_inst[:, :3].astype(np.float32))
    # the lit pass links against lit.frag.glsl's inputs with a shadowed tier's defines; the shadow pass
    # draws from the lit pass's buffers, so one update per frame feeds both
    lit = s.make_pass(gl, n, "lit.frag.glsl", get_tier("ultra").defines(), tints=tints, texture_unit=8)
    shadow = s.make_pass(gl, n, share_with=lit)
    color, depth = gl.renderbuffer((64, 64), 4), gl.depth_renderbuffer((64, 64))
    fbo = gl.framebuffer([color], depth)
    try:
        fbo.use()
        fbo.clear(depth=1.0)
        sent = lit.update(inst)
        shadow.render(np.diag([0.2, 0.2, -0.05, 1.0]))
        assert gl.error == "GL_NO_ERROR"
        assert sent == (n * unit.mesh.vertex_count * 24 if mode == "cpu" else n * 16)
        assert (np.frombuffer(fbo.read(attachment=-1, dtype="f4"), np.float32) < 1.0).any()
    finally:
        gl.detect_framebuffer(0).use()
        for obj in (shadow, lit):
            obj.release()
        for o in (fbo, color, depth):
            o.release()


@pytest.mark.parametrize("method", ["dq", "matrix"])
def test_fewer_influences_skin_with_the_strongest_bones_renormalised(gl: moderngl.Context, method: str) -> None:
    """SKIN_INFLUENCES 2 (the low tiers' knob) = skinning with the two strongest weights renormalised."""
    import dataclasses

    m = models.resolve("CesiumMan" if HAVE_CESIUM else "unit")
    b = bake.bake(m, method, 15, False)
    variant = dataclasses.replace(gpu.variant_for(b), influences=2)
    u = b.clips[0].u(np.linspace(0.1, b.clips[0].duration - 0.1, 6))
    fb = gpu.SkinFeedback(gl, m.mesh, b, variant)
    try:
        gp, _ = fb.run(u)
    finally:
        fb.release()
    w = m.mesh.weights.astype(np.float64).copy()
    assert np.all(np.diff(w, axis=1) <= 1e-6)  # strongest first: the loader's order
    w[:, 2:] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    two = dataclasses.replace(m.mesh, weights=w.astype(np.float32))
    cp, _ = mirror.skin(two, b, u, filtered=variant.filtered)
    diag = m.mesh.bbox_diagonal
    assert np.abs(gp - cp).max() < 1e-5 * diag
    full, _ = mirror.skin(m.mesh, b, u, filtered=variant.filtered)
    multi = (m.mesh.weights[:, 2] > 0.05)
    if multi.any():  # where a third bone matters, dropping it moves the vertex
        assert np.abs(gp - full)[:, multi].max() > 1e-4 * diag


@pytest.mark.parametrize("method", ["dq", "cpu"])
def test_cli_skin_render_draws_the_crowd_in_one_call(tmp_path: Path, method: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from fidelity.cli import main

    out = tmp_path / "crowd.png"
    rc = main(["skin", "render", "unit", "--units", "6", "--method", method, "--size", "160x90",
               "--frames", "1", "--out", str(out), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    unit = models.resolve("unit")
    assert doc["units_pass"]["draw_calls"] == 1 and doc["units_pass"]["instances"] == 6
    assert doc["units_pass"]["triangles"] == unit.mesh.indices.shape[0] // 3 * 6
    if method == "dq":  # one vec4 per unit (+ light masks and effects), never the mesh
        assert doc["bytes_uploaded_per_frame"] < 1024
    else:  # the baseline uploads every skinned vertex of every unit
        assert doc["bytes_uploaded_per_frame"] >= unit.mesh.vertex_count * 6 * 24
    assert out.is_file()
    assert main(["skin", "render", "--units", "0"]) == 2
    assert "--units 0" in capsys.readouterr().err
