"""The profile data: coverage of the fleet and provenance of every published number."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from device_profiles import load_profiles
from device_profiles.model import Figure, GpuProfile

from .conftest import SHARED

FIGURES = SHARED / "data" / "gpu_figures.csv"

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
SPEC_WORDS = ("clock", "gflops", "cores", "alu", "shader", "clusters", "shading", "fma")


def _rows() -> list[dict[str, str]]:
    with FIGURES.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def profiles() -> dict[str, GpuProfile]:
    return {p.id: p for p in load_profiles()}


def test_fleet_covers_vendors_and_generations(profiles: dict[str, GpuProfile]) -> None:
    assert len(profiles) >= 31  # 30 real GPUs and the default
    series = {p.series for p in profiles.values()}
    for s in ("adreno3xx", "adreno4xx", "adreno5xx", "adreno6xx", "adreno7xx", "mali-midgard",
              "mali-bifrost", "mali-valhall", "powervr-rogue", "apple", "tegra-kepler-maxwell"):
        assert s in series, s
    assert {p.vendor for p in profiles.values()} >= {"Qualcomm", "Arm", "Imagination", "Apple", "NVIDIA"}


def test_every_spec_gpu_of_the_figures_table_has_a_profile(profiles: dict[str, GpuProfile]) -> None:
    with_spec = {
        r["gpu"] for r in _rows()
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


def test_benchmark_results_are_rows_of_the_figures_table(profiles: dict[str, GpuProfile]) -> None:
    rows = _rows()
    published = {(r["source_url"], round(float(r["value"].lstrip("~").split()[0]), 2))
                 for r in rows if r["unit"] == "fps" and r["value"].lstrip("~").split()[0]
                 .replace(".", "", 1).isdigit()}
    for p in profiles.values():
        for b in p.benchmarks:
            assert (b.source, round(b.fps, 2)) in published, (p.id, b.benchmark, b.fps)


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


def test_data_files_are_one_per_profile() -> None:
    from device_profiles.store import profiles_dir

    files = sorted(Path(profiles_dir()).glob("*.toml"))
    assert len(files) == len(load_profiles())
