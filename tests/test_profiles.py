"""The profile data: coverage of the fleet and provenance of every published number."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from device_profiles import load_profiles
from device_profiles.model import Figure, GpuProfile

from .conftest import SHARED

FIGURES = SHARED / "data" / "gpu_figures.csv"
FLEET = SHARED / "data" / "gpu_figures_fleet.csv"

# every GPU configuration of the figures table with a spec figure (clock, GFLOPS, cores) -> profile
CSV_TO_PROFILE = {
    "Adreno 302 (Adreno 30x family)": "adreno-302",
    "Adreno 320": "adreno-320",
    "Adreno 330": "adreno-330",
    "Adreno 420": "adreno-420",
    "Adreno 430": "adreno-430",
    "Adreno 510": "adreno-510",
    "Adreno 530": "adreno-530",
    "Adreno 540": "adreno-540",
    "Adreno 630": "adreno-630",
    "Adreno 640": "adreno-640",
    "Adreno 650": "adreno-650",
    "Apple A10 GPU (6-core, GT7600 Plus-derived)": "apple-a10",
    "Apple A10X GPU (12-cluster PowerVR-derived)": "apple-a10x",
    "Apple A11 GPU (3-core, first Apple-designed)": "apple-a11",
    "Apple A12 GPU ('G11P', 4-core)": "apple-a12",
    "Apple A13 GPU (4-core)": "apple-a13",
    "Apple A15 GPU (4-core)": "apple-a15-4core",
    "Apple A15 GPU (5-core)": "apple-a15-5core",
    "Apple A9X GPU (PowerVR Series7XT-based)": "apple-a9x",
    "Mali-G52MC2": "mali-g52mc2",
    "Mali-G52MP1": "mali-g52mp1",
    "Mali-G71MP20": "mali-g71mp20",
    "Mali-G71MP8": "mali-g71mp8",
    "Mali-G72MP12": "mali-g72mp12",
    "Mali-G72MP18": "mali-g72mp18",
    "Mali-G76MP10": "mali-g76mp10",
    "Mali-G76MP12": "mali-g76mp12",
    "Mali-G77MP11": "mali-g77mp11",
    "Mali-T604": "mali-t604",
    "Mali-T628MP6": "mali-t628mp6",
    "Mali-T760MP6": "mali-t760mp6",
    "Mali-T760MP8": "mali-t760mp8",
    "Mali-T880MP12": "mali-t880mp12",
    "Mali-T880MP4": "mali-t880mp4",
    "PowerVR G6200": "powervr-g6200",
    "PowerVR G6430": "powervr-g6430",
    "PowerVR GE8320": "powervr-ge8320",
    "PowerVR GT7600": "powervr-gt7600",
    "PowerVR GX6450": "powervr-gx6450",
    "PowerVR GXA6850 (8-cluster Series6XT)": "powervr-gxa6850",
    "Tegra 4 (ULP GeForce, 72 shaders)": "tegra-4",
    "Tegra K1 (Kepler, 192 CUDA cores)": "tegra-k1",
    "Tegra X1 (Maxwell, 256 CUDA cores)": "tegra-x1",
}
# every GPU of the mass-market table with a benchmark result or spec figures -> profile (None: left
# out, with the reason; a median that does not report the core count maps to no single profile)
FLEET_TO_PROFILE: dict[str, str | None] = {
    "Adreno 304": "adreno-304", "Adreno 305": "adreno-305", "Adreno 306": "adreno-306",
    "Adreno 308": "adreno-308", "Adreno 405": "adreno-405", "Adreno 418": "adreno-418",
    "Adreno 505": "adreno-505", "Adreno 506": "adreno-506", "Adreno 508": "adreno-508",
    "Adreno 509": "adreno-509", "Adreno 512": "adreno-512", "Adreno 610": "adreno-610",
    "Adreno 612": "adreno-612", "Adreno 615": "adreno-615", "Adreno 616": "adreno-616",
    "Adreno 618": "adreno-618", "Adreno 619": "adreno-619", "Adreno 620": "adreno-620",
    "Adreno 642L": "adreno-642l", "Adreno 644": "adreno-644", "Adreno 660": "adreno-660",
    "Adreno 702": "adreno-702", "Adreno 750": "adreno-750", "Adreno 830": "adreno-830",
    "Adreno 302 (Adreno 30x family)": "adreno-302", "Adreno 320": "adreno-320",
    "Adreno 330": "adreno-330", "Adreno 420": "adreno-420", "Adreno 510": "adreno-510",
    "Adreno 530": "adreno-530", "Adreno 630": "adreno-630", "Adreno 640": "adreno-640",
    "Adreno 650": "adreno-650", "Adreno 730": "adreno-730", "Adreno 740": "adreno-740",
    "Mali-T720MP2": "mali-t720mp2", "Mali-T720MP3": "mali-t720mp3", "Mali-T760MP2": "mali-t760mp2",
    "Mali-T764": "mali-t764mp4", "Mali-T820 (MP count not reported)": "mali-t820",
    "Mali-T830MP1": "mali-t830mp1", "Mali-T830MP2": "mali-t830mp2", "Mali-T860MP2": "mali-t860mp2",
    "Mali-T880MP2": "mali-t880mp2", "Mali-T880MP4": "mali-t880mp4",
    "Mali-T604 (MP4 in source name)": "mali-t604", "Mali-T628MP6": "mali-t628mp6",
    "Mali-T760MP6": "mali-t760mp6", "Mali-T760MP8": "mali-t760mp8",
    "Mali-G31 (MP count not reported)": "mali-g31mp2", "Mali-G51 (MP count not reported)": "mali-g51mp4",
    "Mali-G52MP1": "mali-g52mp1", "Mali-G52MC2": "mali-g52mc2", "Mali-G57MC2": "mali-g57mc2",
    "Mali-G57MC3": "mali-g57mc3", "Mali-G68MC4": "mali-g68mc4", "Mali-G71MP2": "mali-g71mp2",
    "Mali-G72MP3": "mali-g72mp3", "Mali-G76MC4": "mali-g76mc4", "Mali-G77MC9": "mali-g77mc9",
    "Mali-G78 (MP count not reported)": "mali-g78mp14", "Mali-G610MC6": "mali-g610mc6",
    "Mali-G615MC6": "mali-g615mc6", "Mali-G715 Immortalis MC11": "mali-g715-mc11",
    "Mali-G720 Immortalis MC12": "mali-g720-mc12", "Mali-G925 Immortalis MC12": "mali-g925-mc12",
    "PowerVR GE8100": "powervr-ge8100", "PowerVR GE8300": "powervr-ge8300",
    "PowerVR GE8320": "powervr-ge8320", "PowerVR GX6250": "powervr-gx6250",
    "PowerVR G6110": "powervr-g6110", "PowerVR G6200": "powervr-g6200",
    "PowerVR G6430": "powervr-g6430", "Xclipse 920": "xclipse-920", "Xclipse 940": "xclipse-940",
    "Tegra K1 (Kepler, 192 CUDA cores)": "tegra-k1", "Tegra X1 (Maxwell, 256 CUDA cores)": "tegra-x1",
    # a result and no spec figure: anchored on the result, as the other anchored profiles
    "Mali-T622": "mali-t622", "Mali-T624MP2": "mali-t624mp2", "Mali-T624MP4": "mali-t624mp4",
    "Mali-T628MP2": "mali-t628mp2", "PowerVR G6230": "powervr-g6230",
    "PowerVR G6400": "powervr-g6400", "PowerVR GX6650": "powervr-gx6650",
    "Mali-T628": None,  # a median of n=2 mixing T628 configurations (a cross-check of the mix)
    "Mali-G71MP1": None,  # a clock only: no rate can be derived
    # medians mixing configurations of GPUs that have profiles (cross-checks at most)
    "Mali-T720 (MP count not reported)": None, "Mali-T760 (MP count not reported)": None,
    "Mali-T830 (MP count not reported)": None, "Mali-T860 (MP count not reported)": None,
    "Mali-T880 (MP count not reported)": None, "Mali-T624 (MP count not reported)": None,
    "Mali-G52 (MC count not reported)": None, "Mali-G57 (MC count not reported)": None,
    "Mali-G68 (MC count not reported)": None, "Mali-G71 (MP count not reported)": None,
    "Mali-G72 (MP count not reported)": None, "Mali-G77 (MC count not reported)": None,
    "Mali-G76": None,
    # OpenGL ES 2.0 only: resolved as unsupported (device_profiles/rules.toml), no profile
    "Mali-400MP4": None, "Mali-400MP1": None, "Tegra 3 (ULP GeForce)": None,
    "Tegra 2 (ULP GeForce)": None, "PowerVR SGX540": None,
}
SPEC_WORDS = ("clock", "gflops", "cores", "alu", "shader", "clusters", "shading", "fma")


def _rows() -> list[dict[str, str]]:
    rows = []
    for path in (FIGURES, FLEET):
        with path.open(newline="") as fh:
            rows += list(csv.DictReader(fh))
    return rows


def _fleet_rows() -> list[dict[str, str]]:
    with FLEET.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def profiles() -> dict[str, GpuProfile]:
    return {p.id: p for p in load_profiles()}


def test_fleet_covers_vendors_and_generations(profiles: dict[str, GpuProfile]) -> None:
    assert len(profiles) >= 90
    series = {p.series for p in profiles.values()}
    for s in ("adreno3xx", "adreno4xx", "adreno5xx", "adreno6xx", "adreno7xx", "mali-midgard",
              "mali-bifrost", "mali-valhall", "powervr-rogue", "apple", "tegra-kepler-maxwell"):
        assert s in series, s
    assert {p.vendor for p in profiles.values()} >= {"Qualcomm", "Arm", "Imagination", "Apple", "NVIDIA",
                                                      "Samsung"}


def test_the_gpus_players_own_are_profiled(profiles: dict[str, GpuProfile]) -> None:
    """At least 35 low- and mid-range GPUs, and every GPU of the mass-market table that has a
    benchmark result or spec figures has its profile (or a stated reason not to)."""
    low_mid = [p for p in profiles.values() if p.segment != "high" and p.id != "generic-gles3-low"]
    assert len(low_mid) >= 35, len(low_mid)
    gpus = {r["gpu"] for r in _fleet_rows()}
    unmapped = sorted(g for g in gpus if g not in FLEET_TO_PROFILE)
    assert not unmapped, f"mass-market GPUs with no mapping: {unmapped}"
    for gpu, pid in FLEET_TO_PROFILE.items():
        assert gpu in gpus, gpu
        if pid is not None:
            assert pid in profiles, (gpu, pid)
    for pid in ("adreno-304", "adreno-305", "adreno-306", "adreno-308", "adreno-405", "adreno-505",
                "adreno-506", "adreno-508", "adreno-509", "adreno-512", "adreno-610", "adreno-612",
                "adreno-615", "adreno-616", "adreno-618", "adreno-619", "adreno-620", "adreno-642l",
                "adreno-644", "adreno-660", "adreno-702", "adreno-750", "mali-t720mp2", "mali-t820",
                "mali-t830mp1", "mali-t830mp2", "mali-t860mp2", "mali-t880mp2", "mali-g31mp2",
                "mali-g51mp4", "mali-g57mc3", "mali-g68mc4", "mali-g76mc4", "mali-g78mp14",
                "mali-g610mc6", "mali-g615mc6", "mali-g710-mc10", "powervr-ge8100", "powervr-ge8300",
                "powervr-ge8322", "powervr-gx6250", "powervr-g6110", "xclipse-920", "mali-t720mp1",
                "mali-t622", "mali-t624mp2", "mali-t624mp4", "mali-t628mp2", "powervr-g6230",
                "powervr-g6400", "powervr-gx6650"):
        assert pid in profiles, pid


def test_anchored_profiles_say_so_and_reproduce_their_result(profiles: dict[str, GpuProfile]) -> None:
    """An anchored profile's rates come from its own result: its figures say how, and the
    calibrated model gives that result back (within rounding)."""
    from simulator.calibrate_job import anchor_target
    from simulator.cost_model import benchmark_fps, load_params
    from simulator.workload import reference_workloads

    params = load_params()
    anchored = [p for p in profiles.values() if p.anchor is not None]
    assert len(anchored) >= 20
    for p in anchored:
        assert p.anchor is not None and p.anchor.reason and p.anchor.shape
        for f in (p.fp32_gflops, p.texel_rate_gtexels, p.bandwidth_gbs):
            assert f.derivation and f.derivation.startswith("anchored"), (p.id, f)
        fps = benchmark_fps(p, reference_workloads()[p.anchor.benchmark], params)
        assert fps == pytest.approx(anchor_target(p, params), rel=0.01), p.id
    # profiles with spec figures are not anchored: the table's spec GPUs keep their specs
    for pid in ("adreno-304", "adreno-306", "adreno-506", "adreno-618", "adreno-660", "mali-t830mp1"):
        assert profiles[pid].anchor is None, pid


def test_unsupported_profiles_are_the_gles2_gpus(profiles: dict[str, GpuProfile]) -> None:
    unsupported = {p.id for p in profiles.values() if not p.supported}
    assert unsupported == {"powervr-sgx543mp3", "powervr-sgx544mp3", "tegra-4"}
    for pid in unsupported:
        p = profiles[pid]
        assert p.gles == "2.0" and "2.0" in (p.unsupported_reason or "")


def test_every_spec_gpu_of_the_figures_table_has_a_profile(profiles: dict[str, GpuProfile]) -> None:
    with FIGURES.open(newline="") as fh:
        figure_rows = list(csv.DictReader(fh))
    with_spec = {
        r["gpu"] for r in figure_rows
        if any(w in r["metric"].lower() for w in SPEC_WORDS) and " or " not in r["gpu"]
        and "vs" not in r["metric"].lower() and r["gpu"] != "Mali-G76"  # Mali-G76 rows are IP-level
    }
    missing = sorted(g for g in with_spec if g not in CSV_TO_PROFILE)
    assert not missing, f"figures-table GPUs with specs but no mapping: {missing}"
    for gpu, pid in CSV_TO_PROFILE.items():
        assert pid in profiles, (gpu, pid)


def _figures(p: GpuProfile) -> list[Figure]:
    figs = [p.fp32_gflops, p.fp16_ratio, p.texel_rate_gtexels, p.bandwidth_gbs, p.max_clock_mhz,
            p.power.gpu_peak_w, p.cpu.draw_call_us]
    figs += [d.battery_wh for d in p.devices]
    return figs


def test_published_sources_come_from_the_figures_table(profiles: dict[str, GpuProfile]) -> None:
    urls = {r["source_url"] for r in _rows()}
    for p in profiles.values():
        for f in _figures(p):
            if f.source != "derived":
                assert f.source in urls, (p.id, f)
        for b in p.benchmarks:
            assert b.source in urls, (p.id, b)
        for s in p.sustained:
            assert s.source in urls or s.source == "derived", (p.id, s)


def test_benchmark_results_are_rows_of_the_figures_tables(profiles: dict[str, GpuProfile]) -> None:
    rows = _rows()
    published = {(r["source_url"], round(float(r["value"].lstrip("~").split()[0]), 2))
                 for r in rows if r["unit"] == "fps" and r["value"].lstrip("~").split()[0]
                 .replace(".", "", 1).isdigit()}
    for p in profiles.values():
        for b in p.benchmarks:
            if b.derivation:  # a published ratio applied to a published result: checked below
                continue
            assert (b.source, round(b.fps, 2)) in published, (p.id, b.benchmark, b.fps)
            if b.samples is not None:  # an aggregate median says how many entries stand behind it
                assert any(f"n={b.samples} device entries" in r["device"] for r in rows
                           if r["source_url"] == b.source and r["value"].startswith(f"{b.fps:g}"[:4]))


def test_a_derived_result_is_the_arithmetic_it_states(profiles: dict[str, GpuProfile]) -> None:
    """A result derived from a published comparison ("A / B = C"): A is the fps of a row it cites,
    B the lead (1 + N %) a comparison row it cites states for that benchmark, C the result, and its
    source the comparison's URL; never pooled; an anchor on it says where it comes from."""
    import re

    lines = FIGURES.read_text().splitlines()
    derived = [(p, b) for p in profiles.values() for b in p.benchmarks if b.derivation]
    assert derived, "the Adreno 430's derived Manhattan result"
    for p, b in derived:
        assert b.derivation is not None and b.source_type.startswith("derived") and not b.pools
        cited = [next(csv.reader([lines[int(n) - 1]]))
                 for n in re.findall(r"gpu_figures\.csv line (\d+)", b.derivation)]
        num = r"(\d+(?:\.\d+)?)"
        got = re.search(f"{num} / {num} = {num}", b.derivation)
        assert got, b.derivation
        a, lead, c = (float(x) for x in got.groups())
        assert c == pytest.approx(b.fps, abs=0.005) and c == pytest.approx(a / lead, abs=0.01)
        # columns: gpu, soc, device, metric, value, unit, source_url, ...
        assert any(r[5] == "fps" and float(r[4].lstrip("~")) == a for r in cited), (p.id, a)
        name = {"manhattan30": "Manhattan", "manhattan31": "Manhattan", "trex": "T-Rex"}[b.benchmark]
        lead_text = f"{name} +{round((lead - 1) * 100)}%"
        comparisons = [r for r in cited if lead_text in r[4]]
        assert comparisons and b.source in {r[6] for r in comparisons}, (p.id, lead_text, b.source)
        if p.anchor is not None and p.anchor.benchmark == b.benchmark:
            assert "gpu_figures.csv line" in p.anchor.reason, p.id


def test_derived_figures_say_how(profiles: dict[str, GpuProfile]) -> None:
    for p in profiles.values():
        for f in _figures(p):
            if f.source == "derived":
                assert f.derivation and len(f.derivation) > 10, (p.id, f)
        assert p.dvfs_basis


def test_profiles_with_benchmarks_exist_for_each_benchmark(profiles: dict[str, GpuProfile]) -> None:
    for bench in ("manhattan30", "manhattan31", "trex"):
        n = sum(1 for p in profiles.values() if any(b.benchmark == bench for b in p.benchmarks))
        assert n >= 5, bench
    assert any(not p.benchmarks and p.id != "generic-gles3-low" for p in profiles.values())
    # both kinds of source are fitted
    kinds = {b.source_kind for p in profiles.values() for b in p.benchmarks}
    assert kinds == {"review", "aggregate"}


def test_data_files_are_one_per_profile() -> None:
    from device_profiles.store import profiles_dir

    files = sorted(Path(profiles_dir()).glob("*.toml"))
    assert len(files) == len(load_profiles())


def test_medians_without_core_count_are_pooled_cross_checks(profiles: dict[str, GpuProfile]) -> None:
    """A median that names no core count mixes configurations: it is either a pooled row (weight 0,
    naming the profiled configurations it pools) or, where one configuration is profiled, an anchor
    marked as a mix's (README: never mix them silently)."""
    pooled = [(p, r) for p in profiles.values() for r in p.benchmarks if r.pools]
    assert len(pooled) >= 12
    for p, r in pooled:
        assert r.weight == 0.0 and p.id in r.pools, p.id
        keys = {(q.family, q.renderer_strings[0]) for q in (profiles[c] for c in r.pools)}
        assert len(keys) == 1, (p.id, keys)  # configurations of one GPU model
        # the row sits on the weakest configuration, the one a bare renderer string resolves to
        from device_profiles.matching import strength

        assert strength(p) == min(strength(profiles[c]) for c in r.pools), p.id
    mixed = {g for g in FLEET_TO_PROFILE if "not reported" in g or g in ("Mali-T622", "Mali-G76")}
    for gpu in mixed:
        pid = FLEET_TO_PROFILE[gpu]
        if pid is not None and profiles[pid].anchor is not None:
            assert profiles[pid].anchor.pooled, (gpu, pid)  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="weight must be 0"):
        from device_profiles.model import BenchmarkResult

        BenchmarkResult(benchmark="manhattan30", fps=1.0, device="x", source="http://x",
                        source_type="aggregator / third-party table", samples=5, pools=["a", "b"])


def test_assumed_figures_are_labelled_and_listed(profiles: dict[str, GpuProfile]) -> None:
    """A figure nobody in the shared data publishes ("commonly cited") is an assumption, not a
    derivation, and `fidelity devices --json` lists a profile's assumed figures."""
    import json
    import subprocess
    import sys

    from device_profiles.model import ASSUMPTION

    assumed = 0
    for p in profiles.values():
        if "commonly cited" in (p.max_clock_mhz.derivation or ""):
            assert p.max_clock_mhz.source_type == ASSUMPTION, p.id
            assumed += 1
        for f in _figures(p):
            if f.source_type == ASSUMPTION:
                assert f.derivation, (p.id, f)
    assert assumed >= 47
    fidelity = str(Path(sys.executable).with_name("fidelity"))
    out = subprocess.run([fidelity, "devices", "--json"], capture_output=True, text=True, timeout=120)
    rows = {r["id"]: r for r in json.loads(out.stdout)}
    assert "max_clock_mhz" in rows["adreno-610"]["assumed_figures"]
    assert "anchor shape" in rows["adreno-610"]["assumed_figures"]
    assert rows["adreno-630"]["assumed_figures"] == []
    assert rows["mali-g78mp14"]["anchored_on_pooled_median"] is True
    assert rows["adreno-610"]["anchored_on_pooled_median"] is False


def test_predict_refuses_a_benchmark_the_gpu_cannot_run() -> None:
    """Manhattan 3.0 is an OpenGL ES 3.0 test: an ES 2.0-only GPU gets a one-line error, exit 2;
    T-Rex (ES 2.0) still predicts."""
    import subprocess
    import sys

    fidelity = str(Path(sys.executable).with_name("fidelity"))
    r = subprocess.run([fidelity, "predict", "--device", "tegra-4", "--benchmark", "manhattan30"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "OpenGL ES 2.0" in r.stderr
    r = subprocess.run([fidelity, "predict", "--device", "tegra-4", "--benchmark", "trex", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and json_fps(r.stdout) > 0


def json_fps(text: str) -> float:
    import json

    return float(json.loads(text)["predicted_fps"])


def test_an_invalid_fleet_file_is_one_line_exit_2(tmp_path: Path) -> None:
    import subprocess
    import sys

    fidelity = str(Path(sys.executable).with_name("fidelity"))
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    r = subprocess.run([fidelity, "fleet", "--weights", str(bad), "--minutes", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "provenance" in r.stderr
