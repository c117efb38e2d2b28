"""GL_RENDERER matching on real strings, odd spellings, unknown models and junk."""

from __future__ import annotations

import pytest

from device_profiles import load_profiles, match
from device_profiles.matching import parse

# (GL_RENDERER as devices report it or as it arrives mangled, expected profile, expected kind)
# None as the profile means "any profile of the family" (the family rule picks a neighbour).
CASES = [
    ("Adreno (TM) 302", "adreno-302", "exact"),
    ("Adreno (TM) 320", "adreno-320", "exact"),
    ("Adreno (TM) 330", "adreno-330", "exact"),
    ("Adreno (TM) 420", "adreno-420", "exact"),
    ("Adreno (TM) 430", "adreno-430", "exact"),
    ("Adreno (TM) 510", "adreno-510", "exact"),
    ("Adreno (TM) 530", "adreno-530", "exact"),
    ("adreno (tm) 540", "adreno-540", "exact"),
    ("Qualcomm Adreno (TM) 630", "adreno-630", "exact"),
    ("  Adreno  (TM)   640 ", "adreno-640", "exact"),
    ("ADRENO 650", "adreno-650", "exact"),
    ("Adreno (TM) 730", "adreno-730", "exact"),
    ("Adreno(TM) 740", "adreno-740", "exact"),
    ("Adreno (TM) 618", "adreno-540", "family"),  # nearest lower known Adreno
    ("Adreno (TM) 950", "adreno-740", "family"),  # a future Adreno lands on the best known
    ("Adreno (TM) 306", "adreno-302", "family"),
    ("Adreno (TM) 200", "adreno-302", "family"),  # older than anything known: the lowest
    ("Mali-T604", "mali-t604", "exact"),
    ("Mali-T628", "mali-t628mp6", "exact"),
    ("Mali-T760", "mali-t760mp6", "family"),  # MP6 and MP8 exist: the weaker one
    ("Mali-T760 MP8", "mali-t760mp8", "exact"),
    ("ARM Mali-T760MP6", "mali-t760mp6", "exact"),
    ("Mali-T880", "mali-t880mp4", "family"),
    ("Mali-T880 MP12", "mali-t880mp12", "exact"),
    ("Mali-G71", "mali-g71mp8", "family"),
    ("Mali-G71 MP20", "mali-g71mp20", "exact"),
    ("Mali-G72", "mali-g72mp12", "family"),
    ("Mali-G72 MP18", "mali-g72mp18", "exact"),
    ("Mali-G76", "mali-g76mp10", "family"),
    ("Mali-G76 MC12", "mali-g76mp12", "exact"),
    ("Mali-G77", "mali-g77mp11", "exact"),
    ("Mali-G77 MC9", "mali-g77mp11", "family"),  # unknown core count of a known model
    ("Mali-G52", "mali-g52mp1", "family"),
    ("Mali-G52 MC2", "mali-g52mc2", "exact"),
    ("Mali-G57 MC2", "mali-g57mc2", "exact"),
    ("Mali-G715-Immortalis MC11", "mali-g715-mc11", "exact"),
    ("Immortalis-G715", "mali-g715-mc11", "exact"),
    ("Mali-G78", "mali-g77mp11", "family"),
    ("Mali-400 MP", None, "family"),
    ("PowerVR Rogue GE8320", "powervr-ge8320", "exact"),
    ("PowerVR Rogue G6200", "powervr-g6200", "exact"),
    ("PowerVR Rogue G6430", "powervr-g6430", "exact"),
    ("PowerVR SGX 544MP", "powervr-sgx544mp3", "exact"),
    ("PowerVR SGX 543", "powervr-sgx543mp3", "exact"),
    ("PowerVR Rogue GE8100", None, "family"),
    ("Imagination Technologies PowerVR Rogue GM9446", None, "family"),
    ("Apple A7 GPU", "powervr-g6430", "exact"),
    ("Apple A8 GPU", "powervr-gx6450", "exact"),
    ("Apple A8X GPU", "powervr-gxa6850", "exact"),
    ("Apple A9 GPU", "powervr-gt7600", "exact"),
    ("Apple A9X GPU", "apple-a9x", "exact"),
    ("Apple A10 GPU", "apple-a10", "exact"),
    ("Apple A10X GPU", "apple-a10x", "exact"),
    ("Apple A11 GPU", "apple-a11", "exact"),
    ("Apple A12 GPU", "apple-a12", "exact"),
    ("Apple A13 GPU", "apple-a13", "exact"),
    ("Apple A14 GPU", "apple-a14", "exact"),
    ("Apple A15 GPU", "apple-a15-4core", "family"),
    ("Apple A16 GPU", "apple-a16", "exact"),
    ("Apple A17 Pro GPU", "apple-a16", "family"),
    ("NVIDIA Tegra X1", "tegra-x1", "exact"),
    ("NVIDIA Tegra K1", "tegra-k1", "exact"),
    ("NVIDIA Tegra 4", "tegra-4", "exact"),
    ("NVIDIA Tegra", None, "family"),
    ("NVIDIA Tegra 3", None, "family"),
    ("Adreno", "adreno-302", "family"),
    ("", "generic-gles3-low", "default"),
    ("   ", "generic-gles3-low", "default"),
    ("llvmpipe (LLVM 15.0.6, 256 bits)", "generic-gles3-low", "default"),
    ("ANGLE (Intel, Intel(R) UHD Graphics 620 Direct3D11 vs_5_0 ps_5_0)", "generic-gles3-low", "default"),
    ("Mesa DRI Intel(R) HD Graphics 4000 (IVB GT2)", "generic-gles3-low", "default"),
    ("\x00\xff\ufffd garbage \u2603", "generic-gles3-low", "default"),
    ("NULL", "generic-gles3-low", "default"),
    ("GeForce GTX 1080/PCIe/SSE2", "generic-gles3-low", "default"),
]


def test_table_is_large() -> None:
    assert len(CASES) >= 40
    assert sum(1 for _, _, k in CASES if k == "default") >= 5


@pytest.mark.parametrize(("text", "profile", "kind"), CASES)
def test_match(text: str, profile: str | None, kind: str) -> None:
    m = match(text)
    assert m.kind == kind, (text, m.profile.id, m.kind)
    if profile is not None:
        assert m.profile.id == profile
    if kind == "family" and profile is None:
        family = parse(text)
        assert family is not None
        assert m.profile.family in (family.family, "apple", "powervr")


@pytest.mark.parametrize("junk", [None, 12345, 3.5, b"Adreno (TM) 530", ["Adreno"], {"a": 1}])
def test_non_strings_get_the_default(junk: object) -> None:
    m = match(junk)
    assert m.kind == "default"
    assert m.profile.id == "generic-gles3-low"


def test_huge_input_is_bounded() -> None:
    m = match("Adreno (TM) 530 " + "x" * 100_000)
    assert m.profile.id == "adreno-530"


def test_every_profile_matches_its_own_strings_exactly_or_by_family() -> None:
    for p in load_profiles():
        for s in p.renderer_strings:
            m = match(s)
            assert m.kind in ("exact", "family"), s
            if m.kind == "exact":
                assert m.profile.id == p.id, (s, m.profile.id)


def test_family_fallback_is_conservative_for_ambiguous_models() -> None:
    # several configurations of one model: the weakest by FP32 GFLOPS
    m = match("Mali-G71")
    same = [p for p in load_profiles() if "Mali-G71" in p.renderer_strings]
    assert len(same) >= 2
    assert m.profile.fp32_gflops.value == min(p.fp32_gflops.value for p in same)
