"""Shader statistics from glslang + SPIRV-Tools (renderer/shader_stats): known counts on small shaders,
every tier's variants valid GLSL ES 3.00, the no-op example, the precision lint, missing tools, the CLI."""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from renderer import op_cost
from renderer.op_cost import StageCost
from renderer.shader_stats import cli, compile, lint, noop_example, spirv_counts, tools
from renderer.shader_stats.compile import ShaderCompileError, compile_source, compile_variant
from renderer.shader_stats.spirv_counts import stage_stats
from renderer.tiers import get_tier, load_tiers
from renderer.variants import all_programs, tier_programs

H = "#version 300 es\n"


@pytest.fixture(autouse=True, scope="module")
def _private_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    # a fresh on-disk cache: every compile in this module really runs the tools, and $HOME is left alone
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FIDELITY_SHADER_CACHE", str(tmp_path_factory.mktemp("shader-cache")))
        compile._memory.clear()
        yield
    compile._memory.clear()


def _frag(body: str, precision: str = "mediump") -> str:
    return f"{H}precision {precision} float;\n{body}"


# -- known counts ------------------------------------------------------------------------------------
def test_two_texture_reads_count_two() -> None:
    src = _frag("uniform sampler2D uA;\nuniform sampler2D uB;\nin highp vec2 vUV;\nout vec4 o;\n"
                "void main() { o = texture(uA, vUV) + texture(uB, vUV * 2.0); }\n")
    s = stage_stats(compile_source(src, "frag"))
    assert s.before.counts.tex == s.after.counts.tex == 2
    assert op_cost.spirv_cost(src, "frag").tex == 2.0
    # vUV * 2.0 is highp (vUV is), the sum of two mediump samples is mediump
    assert (s.after.counts.full, s.after.counts.relaxed) == (1, 1)


def test_mediump_arithmetic_is_relaxed_and_highp_is_full() -> None:
    body = "uniform {p} vec4 uA;\nuniform {p} vec4 uB;\nout {p} vec4 o;\nvoid main() {{ o = uA * uB; }}\n"
    med = stage_stats(compile_source(_frag(body.format(p="mediump")), "frag"))
    high = stage_stats(compile_source(_frag(body.format(p="highp"), "highp"), "frag"))
    for s in (med.before, med.after):
        assert (s.counts.full, s.counts.relaxed) == (0, 1)
    for s in (high.before, high.after):
        assert (s.counts.full, s.counts.relaxed) == (1, 0)
    # the cost adapter: a vec4 multiply is 4 scalar operations, all of them FP16 when mediump
    assert op_cost.spirv_cost(_frag(body.format(p="mediump")), "frag") == StageCost(alu=4.0, relaxed=4.0)
    assert op_cost.spirv_cost(_frag(body.format(p="highp"), "highp"), "frag") == StageCost(alu=4.0)


def test_component_weights_of_the_cost_adapter() -> None:
    # vec3 multiply 3, dot of vec3 5, normalize of vec3 9, vec4 add 4
    src = _frag("uniform vec3 uA;\nuniform vec3 uB;\nout vec4 o;\n"
                "void main() { o = vec4(uA * uB, dot(uA, uB)) + vec4(normalize(uA), 0.0); }\n", "highp")
    assert op_cost.spirv_cost(src, "frag") == StageCost(alu=21.0)


def test_a_point_light_loop_body_is_found_and_other_loops_are_not_it() -> None:
    src = _frag("uniform highp vec4 uPointLight[4];\nuniform highp vec4 uOther[4];\nuniform int uCount;\n"
                "out highp vec4 o;\n"
                "void main() {\n"
                "    highp vec4 sum = vec4(0.0);\n"
                "    for (int i = 0; i < uCount; ++i) { sum = max(sum, uPointLight[i]); }\n"
                "    for (int j = 0; j < 3; ++j) { sum = min(sum, uOther[j]); }\n"
                "    o = sum;\n}\n", "highp")
    s = stage_stats(compile_source(src, "frag"))
    for ms in (s.before, s.after):
        assert len(ms.loops) == 2
        assert [lp.is_light_loop for lp in ms.loops] == [True, False]
        # per iteration: the i < uCount test, the max and ++i; the uOther loop's min is not in it
        assert ms.light_loop.full == 3 and ms.light_loop.tex == 0
        assert ms.light_loop.flow >= 3  # OpLoopMerge, OpBranchConditional, the back edge
        assert ms.counts.full == 6
    c = op_cost.spirv_cost(src, "frag")
    assert c.loop_alu == 6.0  # i < uCount 1, the vec4 max 4, ++i 1
    assert c.alu == 12.0 and c.alu_with_loop(3) == 12.0 + 2 * 6.0  # + the uOther loop's 6, not scaled


def test_implicit_precision_boundaries_are_counted() -> None:
    src = _frag("uniform mediump vec4 uA;\nuniform highp vec4 uB;\nout mediump vec4 o;\n"
                "void main() { o = uA * uB; }\n")
    s = stage_stats(compile_source(src, "frag"))
    # uA converted up for the highp product, the product down into the mediump output
    assert s.after.counts.boundaries == 2 and s.after.counts.conv == 2
    assert s.after.counts.total == sum(s.after.counts.as_dict()[k] for k in spirv_counts.COLUMNS)


# -- every variant of every tier -----------------------------------------------------------------------
def _variants() -> list[tuple[str, str, str, dict[str, int | float]]]:
    out = [(t.name, p.name, f, p.defines) for t, p in all_programs() for f in (p.vertex, p.fragment)]
    out += [(f"{t.name}+ggx", p.name, f, p.defines) for t in load_tiers().tiers
            for p in tier_programs(t, True) for f in (p.vertex, p.fragment)]
    return out


def test_every_variant_of_every_tier_is_valid_es300_and_compiles() -> None:
    seen: set[str] = set()
    for tier, program, file, defines in _variants():
        try:
            c = compile_variant(file, defines)
        except ShaderCompileError as exc:  # a tier that would not run on an ES 3.0 phone
            pytest.fail(f"{tier}/{program} {file}: {exc}")
        assert c.source.startswith("#version 300 es") and c.source_310.startswith("#version 310 es")
        assert c.stage == compile.stage_of(file)
        s = stage_stats(c)
        assert s.after.counts.total > 0 and s.after.counts.total <= s.before.counts.total, (tier, program, file)
        seen.add(c.key)
    assert len(seen) >= 20


def test_validation_is_es300_not_es310() -> None:
    # layout(binding) is ES 3.10: it compiles as the 310 copy, so only the ES 3.00 validation can catch it
    src = _frag("layout(binding = 0) uniform sampler2D uT;\nout vec4 o;\n"
                "void main() { o = texture(uT, vec2(0.5)); }\n")
    with pytest.raises(ShaderCompileError, match=r"(?s)not valid GLSL ES 3\.00.*'binding'"):
        compile_source(src, "frag", name="bad.frag.glsl")
    with pytest.raises(ValueError, match="stage"):
        compile.stage_of("skinning.glsl")


def test_results_are_cached_on_disk(monkeypatch: pytest.MonkeyPatch) -> None:
    src = _frag("uniform vec4 uA;\nout vec4 o;\nvoid main() { o = uA + uA.yzwx; }\n")
    first = compile_source(src, "frag")
    compile._memory.clear()

    def no_tools(*_: object, **__: object) -> object:
        raise AssertionError("a cache hit runs no tool")

    monkeypatch.setattr(tools, "run", no_tools)
    assert compile_source(src, "frag") == first
    assert Path(os.environ["FIDELITY_SHADER_CACHE"], f"{first.key}.json").is_file()


def test_cost_adapter_matches_stage_cost_shape() -> None:
    from renderer.shader_source import assemble

    prog = next(p for t, p in all_programs() if t.name == "ultra" and p.name == "floor")
    frag = op_cost.variant_cost(prog.fragment, prog.defines)
    assert isinstance(frag, StageCost) and 0 < frag.relaxed <= frag.alu and frag.tex >= 5
    assert 0 < frag.loop_alu < frag.alu and frag.loop_tex == 0  # the light loop reads no texture
    v, f, counter = op_cost.count_program(assemble(prog.vertex, prog.defines),
                                          assemble(prog.fragment, prog.defines))
    assert f == frag and v.alu > 0 and counter == op_cost.COMPILER
    doc = op_cost.before_after(["very-low"])
    stages = doc["very-low"]["floor"]
    assert set(stages) == {"vertex", "fragment"}
    assert set(stages["fragment"]) == {"source", "spirv", "spirv_opt"}


# -- the no-op example ---------------------------------------------------------------------------------
def test_noop_example_shows_the_compilers_difference() -> None:
    ex = noop_example.run()
    before, after = ex.difference(False), ex.difference(True)
    # glslang: copying the two bone matrices into locals adds a store and a load each, no arithmetic
    assert before["moves"] == 4 and before["total"] == 4
    assert before["full"] == before["relaxed"] == 0
    # spirv-opt removes the copies: both versions are the same instructions
    assert all(v == 0 for v in after.values()) and ex.identical_after()
    text = noop_example.report(ex)
    assert "locals - direct" in text and "+4" in text


# -- the precision lint --------------------------------------------------------------------------------
def test_lint_finds_a_planted_full_precision_operation_on_mediump() -> None:
    src = _frag("uniform mediump vec4 uA;\nuniform mediump vec4 uB;\nout mediump vec4 o;\n"
                "highp vec4 product(highp vec4 x, highp vec4 y) {\n    return x * y;\n}\n"
                "void main() { o = product(uA, uB); }\n")
    found = lint.lint_stage(compile_source(src, "frag"))
    planted = [f for f in found if f.kind == "full-on-mediump"]
    assert len(planted) == 1
    f = planted[0]
    assert f.opcode == "OpFMul" and f.code == "return x * y;" and set(f.operands) == {"uA", "uB"}
    assert f.line == 7  # of the assembled source: #version is line 1
    conversions = [f for f in found if f.kind == "conversion"]
    assert len(conversions) == 3  # uA and uB up, the product down


def test_lint_finds_a_highp_operand_promoting_mediump_ones() -> None:
    src = _frag("uniform mediump vec4 uA;\nuniform mediump vec4 uB;\nuniform highp float uT;\n"
                "out mediump vec4 o;\nvoid main() { o = mix(uA, uB, uT); }\n")
    found = lint.lint_stage(compile_source(src, "frag"))
    promoted = [f for f in found if f.kind == "promoted"]
    assert [f.opcode for f in promoted] == ["FMix"] and {"uA", "uB"} <= set(promoted[0].operands)
    # the fix: the weight at mediump, one scalar conversion instead of two vectors up and one down
    fixed = src.replace("mix(uA, uB, uT)", "mix(uA, uB, w)").replace("void main() {",
                                                                    "void main() { mediump float w = uT;")
    found = lint.lint_stage(compile_source(fixed, "frag"))
    assert [f.kind for f in found] == ["conversion"]


def test_shipping_shaders_have_no_highp_work_on_mediump() -> None:
    kinds: dict[str, list[str]] = {}
    for tier, program, file, defines in _variants():
        if tier.endswith("+ggx"):
            continue
        for f in lint.lint_stage(compile_variant(file, defines), program, file):
            if f.kind == "full-on-mediump" and f.where.startswith("blinn_phong.glsl") and lint.explain(f):
                continue  # the one deliberate exception: the lobe's highp argument, against fp16 banding
            kinds.setdefault(f.kind, []).append(f"{tier}/{program} {f.where}: {f.message}")
    assert not kinds.get("full-on-mediump") and not kinds.get("promoted"), kinds
    # the flipbook fix: its conversions are the blend weight and the decoded motion vector, once each
    prog = next(p for t, p in all_programs() if t.name == "ultra" and p.name == "vfx")
    vfx = lint.lint_stage(compile_variant(prog.fragment, prog.defines), prog.name, prog.fragment)
    assert [f.kind for f in vfx] == ["conversion", "conversion"] and all(lint.explain(f) for f in vfx)


def test_ggx_reference_findings_are_explained() -> None:
    p = next(p for p in tier_programs(get_tier("ultra"), True) if p.name == "props")
    found = lint.lint_stage(compile_variant(p.fragment, p.defines), p.name, p.fragment)
    assert any(f.kind == "full-on-mediump" and f.where.startswith("ggx.glsl") for f in found)
    assert all(lint.explain(f, shading_ggx=True) for f in found)


# -- missing tools -------------------------------------------------------------------------------------
def test_missing_tools_name_the_debian_packages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = tools.find_tools()  # the real run first: the tools are here
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(tools.ShaderToolsMissing, match="glslang-tools and spirv-tools") as info:
        tools.find_tools()
    assert isinstance(info.value, RuntimeError)
    compile._memory.clear()
    with pytest.raises(tools.ShaderToolsMissing):
        compile_source(_frag("out vec4 o;\nvoid main() { o = vec4(1.0); }\n"), "frag")
    # only the SPIRV-Tools missing: only that package is named
    (tmp_path / "glslangValidator").symlink_to(real.glslang)
    with pytest.raises(tools.ShaderToolsMissing, match="spirv-tools") as info:
        tools.find_tools()
    assert "glslang-tools" not in str(info.value)


# -- the CLI -------------------------------------------------------------------------------------------
def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    parser = argparse.ArgumentParser(prog="fidelity")
    sub = parser.add_subparsers(dest="command", required=True)
    cli.register(sub)
    args = parser.parse_args(["shader-stats", *argv])
    assert args.func(args) == 0
    return capsys.readouterr().out


def test_cli_prints_the_profiler_table(capsys: pytest.CaptureFixture[str]) -> None:
    out = _run(["--tier", "ultra", "--optimized"], capsys)
    lines = out.splitlines()
    head = next(line for line in lines if line.startswith("program"))
    assert head.split() == ["program", "stage", "file", "full", "half", "tex", "conv", "flow", "moves",
                            "other", "total", "loop"]
    floor = next(line.split() for line in lines if line.startswith("floor") and "frag" in line)
    s = stage_stats(compile_variant("floor.frag.glsl", next(
        p.defines for t, p in all_programs() if t.name == "ultra" and p.name == "floor")))
    assert int(floor[10]) == s.after.counts.total and int(floor[11]) == s.after.light_loop.total


def test_cli_json_diff_lint_and_noop(capsys: pytest.CaptureFixture[str]) -> None:
    doc = json.loads(_run(["--tier", "very-low", "--json"], capsys))
    stages = doc["tiers"]["very-low"]
    assert {s["program"] for s in stages} >= {"floor", "props", "units", "vfx"}
    assert all({"spirv", "spirv_opt"} <= set(s) for s in stages)
    assert stages[0]["spirv_opt"]["counts"]["total"] <= stages[0]["spirv"]["counts"]["total"]

    out = _run(["--diff", "very-low", "ultra", "--optimized"], capsys)
    assert "defines changed:" in out and "POINT_LIGHTS 0 -> 4" in out and "(only in ultra)" in out
    diff = json.loads(_run(["--diff", "low", "medium", "--json"], capsys))
    assert diff["defines_changed"]["SHADOW_DYNAMIC"] == [0, 1]

    lint_doc = json.loads(_run(["--lint", "--json", "--tier", "medium"], capsys))
    assert lint_doc["summary"]["promoted"] == lint_doc["unexplained"] == 0
    # the only highp work on mediump data is the Blinn-Phong lobe's argument, kept against fp16 banding
    assert {f["where"].split(":")[0] for f in lint_doc["findings"] if f["kind"] == "full-on-mediump"} == {
        "blinn_phong.glsl"}
    assert "precision lint" in _run(["--lint", "--tier", "low"], capsys)

    noop = json.loads(_run(["--noop-example", "--json"], capsys))
    assert noop["before"]["local_minus_direct"]["moves"] == 4 and noop["identical_after_spirv_opt"]


@pytest.mark.parametrize("argv,needle", [
    (["--tier", "potato"], "unknown tier"),
    (["--diff", "low", "potato"], "unknown tier"),
    (["--diff", "low", "high", "--lint"], "cannot be combined"),
    (["--diff", "low", "high", "--tier", "low"], "drop --tier"),
    (["--noop-example", "--tier", "low"], "drop --tier"),
])
def test_cli_bad_input_is_a_usage_error(argv: list[str], needle: str) -> None:
    parser = argparse.ArgumentParser(prog="fidelity")
    cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["shader-stats", *argv])
    with pytest.raises(cli.UsageError, match=needle):
        args.func(args)
