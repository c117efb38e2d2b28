"""The one GL_RENDERER resolver (device_profiles.match): real strings, odd spellings, unknown models,
unsupported GPUs and junk; the corpus through the CLI and the simulator (the HTTP endpoint:
tests/test_service_api.py); family fallback never to a stronger GPU."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from device_profiles import get_profile, load_profiles, match
from device_profiles.matching import build_index, parse, strength
from device_profiles.shipping import shipping

CORPUS = Path(__file__).with_name("data") / "gl_renderer_corpus.txt"
FIDELITY = str(Path(sys.executable).with_name("fidelity"))


def corpus() -> list[str]:
    return [line for line in CORPUS.read_text().splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


# (GL_RENDERER as devices report it or as it arrives mangled, expected profile, expected kind)
CASES = [
    ("Adreno (TM) 302", "adreno-302", "exact"),
    ("Adreno (TM) 306", "adreno-306", "exact"),
    ("adreno (tm) 540", "adreno-540", "exact"),
    ("Qualcomm Adreno (TM) 630", "adreno-630", "exact"),
    ("  Adreno  (TM)   640 ", "adreno-640", "exact"),
    ("ADRENO 650", "adreno-650", "exact"),
    ("Adreno(TM) 740", "adreno-740", "exact"),
    ("Adreno (TM) 642L", "adreno-642l", "exact"),
    # the bugs of issue 12: never a stronger GPU, never across a generation upward
    ("Adreno (TM) 610", "adreno-610", "exact"),  # was adreno-540, a flagship ~4x faster
    ("Adreno (TM) 506", "adreno-506", "exact"),  # was adreno-430
    ("ANGLE (Qualcomm, Adreno (TM) 640, OpenGL ES 3.2)", "adreno-640", "exact"),  # was the default
    ("PowerVR Rogue GX6450", "powervr-gx6450", "exact"),  # was powervr-sgx543mp3
    ("PowerVR Rogue GE8322", "powervr-ge8322", "exact"),  # was powervr-sgx543mp3
    ("Adreno (TM) 725", "adreno-620", "family"),  # pooled with the 6xx: 702 is an entry part
    ("Adreno (TM) 710", "adreno-619", "family"),
    ("Adreno (TM) 722", "adreno-620", "family"),
    ("Adreno (TM) 613", "adreno-612", "family"),  # the nearest number below (was the 512)
    ("Adreno (TM) 643", "adreno-642l", "family"),  # not the 640 flagship numbered further below
    ("Adreno (TM) 950", "adreno-830", "family"),  # a future Adreno lands on the best known
    ("Adreno (TM) 605", "adreno-509", "family"),  # below every 6xx: the previous generation
    ("Adreno (TM) 200", "adreno-2xx", "rule"),  # OpenGL ES 2.0 only
    ("Mali-T604", "mali-t604", "family"),  # the model alone names no configuration
    ("Mali-T604 MP4", "mali-t604", "exact"),
    ("Mali-T628", "mali-t628mp2", "family"),  # no core count: the weakest (was MP6)
    ("Mali-T720", "mali-t720mp1", "family"),
    ("Mali-T624", "mali-t624mp2", "family"),
    ("Mali-T622", "mali-t622", "family"),
    ("PowerVR Rogue G6230", "powervr-g6230", "exact"),
    ("PowerVR Rogue GX6650", "powervr-gx6650", "exact"),
    ("Mali-T760", "mali-t760mp2", "family"),  # MP2, MP6 and MP8 report it: the weakest
    ("Mali-T760 MP8", "mali-t760mp8", "exact"),
    ("ARM Mali-T760MP6", "mali-t760mp6", "exact"),
    ("Mali-T830 MP3", "mali-t830-mc3-scaled", "scaled"),  # a core count without a profile
    ("Mali-G68", "mali-g68-mc2-scaled", "scaled"),  # the MP2 ships: not the profiled MC4
    ("Mali-G71", "mali-g71-mc1-scaled", "scaled"),  # the MP1 ships (Exynos 7872)
    ("Mali-G51", "mali-g51mp4", "family"),  # no core count: not exact, MP4 the only one known
    ("Mali-G71 MP20", "mali-g71mp20", "exact"),
    ("Mali-G52", "mali-g52mp1", "family"),
    ("Mali-G52 MC2", "mali-g52mc2", "exact"),
    ("Mali-G52 MP6", "mali-g52-mc6-scaled", "scaled"),
    ("Mali-G76 MC12", "mali-g76mp12", "exact"),
    ("Mali-G77 MC9", "mali-g77mc9", "exact"),
    ("Mali-G715-Immortalis MC11", "mali-g715-mc11", "exact"),
    ("Immortalis-G715", "mali-g715-mc11", "family"),  # the smallest Immortalis G715
    ("Mali-G715", "mali-g715-mc7-scaled", "scaled"),  # the Pixel 8's MC7
    ("PowerVR Rogue Han", "generic-gles3-low", "default"),  # a code name without a source
    ("tegra", "generic-gles3-low", "default"),
    ("Mali-G510", "mali-g57-mc1-scaled", "family"),  # the G57 at its smallest (MP1)
    ("Mali-G310", "mali-g31mp2", "family"),
    ("Mali-400 MP", "mali-utgard", "rule"),
    ("PowerVR Rogue G6200", "powervr-g6200", "exact"),
    ("PowerVR Rogue IMG8322", "powervr-ge8322", "rule"),
    ("Imagination Technologies PowerVR Rogue GM9446", "powervr-ge8322", "family"),
    ("PowerVR SGX 544MP", "powervr-sgx544mp3", "exact"),
    ("PowerVR SGX 540", "powervr-sgx", "rule"),
    ("Apple A7 GPU", "powervr-g6430", "exact"),
    ("Apple A9X GPU", "apple-a9x", "exact"),
    ("Apple A15 GPU", "apple-a15-4core", "family"),
    ("Apple A17 Pro GPU", "apple-a16", "family"),
    ("Apple A12X GPU", "apple-a12", "family"),
    ("NVIDIA Tegra X1", "tegra-x1", "exact"),
    ("NVIDIA Tegra 4", "tegra-4", "exact"),
    ("NVIDIA Tegra 3", "tegra-2-3", "rule"),
    ("Samsung Xclipse 920", "xclipse-920", "exact"),
    ("ANGLE (Samsung Xclipse 920) on Vulkan 1.1.179", "xclipse-920", "exact"),
    ("adreno-530", "adreno-530", "exact"),  # a profile id names its profile
    ("apple-a15-5core", "apple-a15-5core", "exact"),
    ("Adreno", "generic-gles3-low", "default"),  # a family without a model: cannot tell
    ("NVIDIA Tegra", "generic-gles3-low", "default"),
    ("", "generic-gles3-low", "default"),
    ("   ", "generic-gles3-low", "default"),
    ("llvmpipe (LLVM 15.0.6, 256 bits)", "generic-gles3-low", "default"),
    ("ANGLE (Intel, Intel(R) UHD Graphics 620 Direct3D11 vs_5_0 ps_5_0)", "generic-gles3-low", "default"),
    ("\x00\xff\ufffd garbage \u2603", "generic-gles3-low", "default"),
    ("GeForce GTX 1080/PCIe/SSE2", "generic-gles3-low", "default"),
]
UNSUPPORTED = {"adreno-2xx", "mali-utgard", "powervr-sgx", "tegra-2-3", "powervr-sgx544mp3",
               "tegra-4", "powervr-sgx543mp3"}


@pytest.mark.parametrize(("text", "profile", "kind"), CASES)
def test_match(text: str, profile: str, kind: str) -> None:
    m = match(text)
    assert (m.profile_id, m.kind) == (profile, kind), m.via
    assert m.via
    assert m.supported == (profile not in UNSUPPORTED)
    assert bool(m.configuration) == m.supported  # every answer says which configuration it assumed
    if not m.supported:
        assert m.reason and "OpenGL ES 2.0" in m.reason and m.settings_profile == ""


@pytest.mark.parametrize("junk", [None, 12345, 3.5, b"Adreno (TM) 530", ["Adreno"], {"a": 1}])
def test_non_strings_get_the_default(junk: object) -> None:
    m = match(junk)
    assert (m.kind, m.profile_id) == ("default", "generic-gles3-low")


def test_huge_input_is_bounded() -> None:
    assert match("Adreno (TM) 530 " + "x" * 100_000).profile_id == "adreno-530"


def test_device_model_picks_the_configuration() -> None:
    assert match("Mali-G71", "Samsung Galaxy S8 (Exynos 8895)").profile_id == "mali-g71mp20"
    assert match("Mali-G71", "Huawei Mate 9").profile_id == "mali-g71mp8"
    m = match("Mali-G71", "SM-X000")
    assert (m.kind, m.profile_id) == ("scaled", "mali-g71-mc1-scaled")
    assert "MC1 assumed" in m.configuration and "soc_table.csv line 65" in m.configuration
    # a device model must name one device: a letter or one word of a device's name picks nothing
    for junk in ("x", "Galaxy", "S21"):
        assert match("Mali-G78", junk).kind == "family", junk
    assert match("Mali-G78", "Samsung Galaxy S21 5G").profile_id == "mali-g78mp14"


def test_a_string_without_core_count_never_gets_a_stronger_configuration() -> None:
    """Mali drivers on Android report "Mali-T628", no MP count: never stronger than the weakest
    profiled configuration, even for a phone of a configuration without a profile (the Honor 6 is a
    T628 MP4), and never `exact` without a device model that names the configuration."""
    for text in ("Mali-T628", "Mali-T720", "Mali-T760", "Mali-G71", "Mali-G52", "Mali-T624"):
        m = match(text, "Huawei Honor 6")
        key = parse(text)
        assert key is not None
        configs = [p for p in load_profiles() for s in p.renderer_strings
                   if (parse(s).family, parse(s).model) == (key.family, key.model)]  # type: ignore[union-attr]
        assert len({p.id for p in configs}) >= 2, text
        assert m.kind in ("family", "scaled"), text
        assert strength(m.profile) <= min(strength(p) for p in configs), text  # type: ignore[arg-type]
        assert "assumed" in m.configuration and "smallest" in m.configuration, m.configuration
    # a core count still picks its own configuration
    assert match("Mali-T628 MP6").profile_id == "mali-t628mp6"
    assert match("Mali-T628 MP6").configuration == "MC6: named in the string"


def test_adreno_fallback_pools_the_previous_generation() -> None:
    """An unknown 7xx takes the nearest class among the 6xx of its class or below and the 7xx
    numbered below it, never the entry 702 when a nearer, not stronger model exists; never above the
    730."""
    for text in ("Adreno (TM) 710", "Adreno (TM) 720", "Adreno (TM) 722", "Adreno (TM) 725"):
        m = match(text)
        assert m.kind == "family" and m.profile_id != "adreno-702", text
        assert strength(m.profile) <= strength(get_profile("adreno-730"))  # type: ignore[arg-type]
        assert strength(m.profile) > strength(get_profile("adreno-702"))  # type: ignore[arg-type]


def test_adreno_fallback_takes_the_nearest_number_not_the_strongest() -> None:
    """Within the pool the nearest class and number below wins (a 613 is a 612/610 class part, a
    643 sits by the 642L), the cap above still bounds it; the answer is never stronger than the
    strongest-in-pool pick it replaced."""
    for text, want, was in (("Adreno (TM) 613", "adreno-612", "adreno-512"),
                            ("Adreno (TM) 643", "adreno-642l", "adreno-640")):
        m = match(text)
        assert (m.kind, m.profile_id) == ("family", want), m.via
        assert strength(m.profile) <= strength(get_profile(was))  # type: ignore[arg-type]
        assert f": {want.removeprefix('adreno-')}," in m.via


def test_bare_mali_strings_are_the_smallest_shipping_configuration() -> None:
    """A Mali string without core count (as Android drivers report it) resolves to the smallest
    configuration of shipping.toml: its profile where it has one (`family`), else the nearest profiled
    configuration scaled down to it (`scaled`), the source in `via` and in `configuration`; the
    settings it gets are never a stronger GPU's."""
    table = shipping()
    checked = 0
    for row in table.mali:
        ship = row.smallest()
        profiled = [p for p in load_profiles() if p.family == "mali" and p.core_count
                    and any((parse(s).family, parse(s).model) == ("mali", row.model)  # type: ignore[union-attr]
                            for s in p.renderer_strings)]
        if ship is None or not profiled:
            continue
        checked += 1
        m = match(f"Mali-{row.model.upper()}")
        assert m.profile is not None and m.profile.core_count == ship.cores, (row.model, m.via)
        assert ship.source in m.via and ship.source in m.configuration, m.via
        assert m.kind != "exact"
        weakest = min(strength(p) for p in profiled)
        assert strength(m.profile) <= weakest + 1e-6, (row.model, m.profile_id)
        if any(p.core_count == ship.cores for p in profiled):
            assert m.kind == "family" and m.settings_profile == m.profile_id
        else:
            assert m.kind == "scaled" and m.profile_id == f"mali-{row.model}-mc{ship.cores}-scaled"
            assert strength(get_profile(m.settings_profile)) <= strength(m.profile)
    assert checked >= 20
    # the ones the data names below every profile
    assert match("Mali-G68").profile_id == "mali-g68-mc2-scaled"
    assert match("Mali-G71").profile_id == "mali-g71-mc1-scaled"
    assert match("Mali-G57").profile_id == "mali-g57-mc1-scaled"
    # a device model naming the profiled phone still picks it; a core count picks its own
    assert match("Mali-G68", "Samsung Galaxy A53 5G").profile_id == "mali-g68mc4"
    assert match("Mali-G68 MC4").profile_id == "mali-g68mc4"


def test_an_immortalis_string_is_the_smallest_immortalis_configuration() -> None:
    """Immortalis is the name of the large configurations: "Immortalis-G715" is the MC11 the data
    names Immortalis, "Mali-G715" the Pixel 8's MC7."""
    m = match("Immortalis-G715")
    assert (m.kind, m.profile_id) == ("family", "mali-g715-mc11") and "Immortalis-G715 MC11" in m.via
    m = match("Mali-G715")
    assert (m.kind, m.profile_id) == ("scaled", "mali-g715-mc7-scaled")
    assert m.profile is not None and m.profile.core_count == 7


def test_mali_family_fallback_takes_no_more_cores_than_ship() -> None:
    """Held out, the Mali-G78 falls to the nearest model below, the G68: at its smallest shipping
    configuration (MP2), not the profiled MC4."""
    profiles = load_profiles()
    rest = tuple(p for p in profiles if p.id != "mali-g78mp14")
    m = match("Mali-G78", index=build_index(rest))
    assert m.kind == "family" and m.profile is not None, m.via
    assert m.profile.core_count == 2 and m.profile_id == "mali-g68-mc2-scaled", m.via
    assert "g68" in m.via and "gpu_figures.csv line 444" in m.via
    assert strength(m.profile) < strength(get_profile("mali-g68mc4"))
    assert m.settings_profile and strength(get_profile(m.settings_profile)) <= strength(m.profile)
    _family_checks("Mali-G78", m, build_index(rest))


def test_scaled_profiles_scale_the_cores_and_keep_the_memory() -> None:
    m = match("Mali-G76 MC6")
    assert m.kind == "scaled" and m.profile is not None
    sib = get_profile("mali-g76mc4")
    assert m.profile.core_count == 6
    assert m.profile.fp32_gflops.value == pytest.approx(sib.fp32_gflops.value * 1.5, rel=1e-3)
    assert m.profile.bandwidth_gbs.value == sib.bandwidth_gbs.value
    assert "mali-g76mc4" in m.via
    # the settings it gets are never those of a stronger GPU: here its sibling's (weaker)
    assert m.settings_profile == "mali-g76mc4"
    down = match("Mali-G615 MC2")  # scaled down from the MC6: the MC6's settings would be too strong
    assert down.settings_profile != "mali-g615mc6"
    assert strength(get_profile(down.settings_profile)) <= strength(down.profile)  # type: ignore[arg-type]


def test_every_profile_string_is_exact_or_its_configurations_weakest() -> None:
    for p in load_profiles():
        for s in p.renderer_strings:
            m = match(s)
            assert m.kind in ("exact", "family", "scaled"), s
            if m.kind == "exact":
                assert m.profile_id == p.id, (s, m.profile_id)
            else:
                assert strength(m.profile) <= strength(p)  # type: ignore[arg-type]
            assert match(s, p.device.name).profile_id == p.id  # the device model decides


def test_the_corpus_is_large_and_real() -> None:
    strings = corpus()
    assert len(strings) >= 150
    assert len(set(strings)) == len(strings)
    kinds = {match(s).kind for s in strings}
    assert kinds == {"exact", "rule", "family", "scaled", "default"}
    assert sum(1 for s in strings if not match(s).supported) >= 10


def _family_checks(text: str, m: object, index: object = None) -> None:
    key = parse(text)
    assert key is not None and key.model
    pick = m.profile  # type: ignore[attr-defined]
    assert pick is not None and pick.supported, text
    # a configuration scaled at match time reports no string of its own: its name names the model
    pkey = parse(pick.renderer_strings[0] if pick.renderer_strings else pick.name)
    assert pkey is not None
    if key.family == "adreno":  # never across a generation upward
        assert pkey.gen <= key.gen, (text, pick.id)
    if key.family == "powervr":  # Rogue never falls to SGX
        assert pick.series != "powervr-sgx", (text, pick.id)
    # no stronger than any profiled model of its family numbered above the string
    from device_profiles.matching import _above, _index

    idx = index if index is not None else _index()
    above = [p for k, p in idx.keys if k.family == key.family and p.supported and _above(key, k)]  # type: ignore[attr-defined]
    assert all(strength(pick) <= strength(p) for p in above), (text, pick.id)


def test_family_fallback_on_the_corpus_is_never_stronger_than_the_numbering_allows() -> None:
    from device_profiles.matching import _index

    profiled = {(k.family, k.model) for k, _ in _index().keys}
    fam = [(s, match(s)) for s in corpus() if match(s).kind == "family"
           and (parse(s).family, parse(s).model) not in profiled]  # type: ignore[union-attr]
    assert len(fam) >= 20
    for s, m in fam:
        _family_checks(s, m)


# Held out, these profiles fall to a slightly stronger neighbour: the numbering inverts there
# (data, not logic: two 1-2-entry medians, clocks below the neighbour's, a 2023 entry part below a
# 2017 mid-range one). The list is exact: any new inversion fails the test.
KNOWN_INVERSIONS = {
    "adreno-702": "7xx entry part, weaker than the 5xx mid-range parts numbered below it",
    "mali-t860mp2": "546 MHz MP2 against the T830 MP1 at 1000 MHz",
    "adreno-612": "anchored on 2 entries, below the 610's single entry",
    "adreno-306": "400 MHz against the 305's 450 MHz",
    "adreno-642l": "the 640 (a flagship) is numbered below it",
    "mali-t720mp1": "a single-core entry part: every profiled Mali numbered below has more cores",
}


def test_held_out_profiles_fall_to_a_neighbour_that_is_not_stronger() -> None:
    """Remove each GPU model from the profiles and resolve its own string: the answer must not be
    stronger than the removed GPU, except where the numbering itself inverts (listed)."""
    profiles = load_profiles()
    stronger: dict[str, float] = {}
    held = 0
    for p in profiles:
        if p.id == "generic-gles3-low" or not p.supported:
            continue
        for s in p.renderer_strings:
            key = parse(s)
            assert key is not None
            rest = tuple(q for q in profiles if not any(
                (k.family, k.model) == (key.family, key.model)
                for k in (parse(t) for t in q.renderer_strings) if k is not None))
            m = match(s, index=build_index(rest))
            held += 1
            assert m.supported and m.profile is not None
            if m.kind == "family":  # the logic holds against the reduced set too
                _family_checks(s, m, build_index(rest))
            ratio = strength(m.profile) / strength(p)
            if ratio > 1.0:
                stronger[p.id] = ratio
    assert held >= 100
    assert set(stronger) == set(KNOWN_INVERSIONS), stronger
    assert max(stronger.values()) < 2.0


def test_entry_points_agree_on_the_corpus_cli_and_simulator() -> None:
    """`fidelity devices --match-file` (a real process) and the simulator's resolver give the
    in-process answer for every string; the simulator refuses unsupported and unknown GPUs."""
    from simulator.cli import UsageError, resolve_device

    strings = corpus()
    r = subprocess.run([FIDELITY, "devices", "--match-file", str(CORPUS), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    cli = json.loads(r.stdout)
    assert [c["input"] for c in cli] == strings
    for s, c in zip(strings, cli, strict=True):
        m = match(s)
        assert c == m.as_dict(), s
        if m.kind == "default" or not m.supported:
            with pytest.raises(UsageError):
                resolve_device(s)
        else:
            assert resolve_device(s).id == m.profile_id, s


def test_simulator_refuses_an_unsupported_gpu_with_a_clear_message() -> None:
    for device in ("Mali-400 MP", "tegra-4", "PowerVR SGX 543"):
        r = subprocess.run([FIDELITY, "simulate", "--device", device, "--minutes", "1"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, device
        assert "unsupported GPU" in r.stderr and "OpenGL ES 2.0" in r.stderr
        assert "Traceback" not in r.stderr
