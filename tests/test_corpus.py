"""The resolver over what real devices report (tests/data/renderer_names_devices.txt, a copy of
../shared/data/renderer_names_devices.txt: 136 names, each with example devices): every name gets a
profile, an unsupported class or the conservative default; none gets more cores than the smallest
configuration that ships unless the string names its cores, none a stronger part than a profiled
sibling of more cores, and every answer says which configuration it assumed."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from device_profiles import load_profiles, match
from device_profiles.matching import parse, strength
from device_profiles.shipping import shipping
from device_profiles.store import DEFAULT_ID

from .conftest import SHARED

COPY = Path(__file__).with_name("data") / "renderer_names_devices.txt"
_PROVENANCE_LINES = 2  # the copy's own header, above the original's


def names() -> list[tuple[str, list[str]]]:
    out = []
    for line in COPY.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, devices = line.split("\t")
        out.append((name, [d.strip() for d in devices.split(";") if d.strip()]))
    return out


def test_the_copy_is_the_shared_corpus() -> None:
    copy = COPY.read_text().splitlines()
    assert copy[:_PROVENANCE_LINES][0].startswith("# Copied unchanged")
    assert copy[_PROVENANCE_LINES:] == (SHARED / "data" / "renderer_names_devices.txt").read_text().splitlines()
    assert len(names()) == 136


def _configs(family: str, model: str) -> list[object]:
    return [p for p in load_profiles() if p.core_count and any(
        (k.family, k.model) == (family, model) for k in (parse(s) for s in p.renderer_strings) if k)]


def test_every_name_resolves_conservatively() -> None:
    default = next(p for p in load_profiles() if p.id == DEFAULT_ID)
    kinds: Counter[str] = Counter()
    bare = 0
    for name, _ in names():
        m = match(name)
        kinds[m.kind] += 1
        assert m.profile is not None or m.unsupported_class is not None, name
        if not m.supported:
            assert m.reason and m.kind == "rule", name
            continue
        assert m.configuration, name  # every answer says what it assumed
        assert m.profile is not None
        if m.kind == "default":
            assert m.profile is default
            continue
        assert strength(m.profile) > strength(default), name
        key = parse(name)
        assert key is not None and key.model, name
        if key.family != "mali":
            continue
        if key.cores is not None:  # the string names its cores: that configuration
            assert m.profile.core_count == key.cores, (name, m.profile_id)
            continue
        bare += 1
        assert m.kind in ("family", "scaled"), (name, m.kind)  # never exact on the model alone
        row = shipping().mali_model(key.model)
        ship = row.smallest("immortalis" in name.lower()) if row is not None else None
        if m.profile.core_count is not None and ship is not None:
            assert m.profile.core_count <= ship.cores, (name, m.profile_id, ship)
            assert ship.source in m.configuration, m.configuration
        bigger = [p for p in _configs("mali", key.model)
                  if m.profile.core_count is not None and p.core_count > m.profile.core_count]  # type: ignore[attr-defined]
        assert all(strength(m.profile) <= strength(p) for p in bigger), (name, m.profile_id)  # type: ignore[arg-type]
    assert bare >= 20
    assert kinds["exact"] >= 80 and kinds["family"] >= 15 and kinds["scaled"] >= 3, kinds
    assert kinds["default"] >= 15 and kinds["rule"] >= 1, kinds


def test_code_names_get_a_part_only_with_a_source() -> None:
    """The PowerVR Rogue code names and a bare 'tegra' name no part: the conservative default,
    saying why; the one device a source ties to 'tegra' (the Nexus 9, a Tegra K1) gets the K1."""
    for name in ("PowerVR ROGUE HAN", "PowerVR ROGUE HOOD", "PowerVR ROGUE LANDO",
                 "PowerVR ROGUE MARLOWE", "tegra"):
        m = match(name)
        assert (m.kind, m.profile_id) == ("default", DEFAULT_ID), (name, m.via)
        assert "names no" in m.via or "does not name" in m.via or "nothing in" in m.via, m.via
        for device in dict(names())[name]:
            if device != "google nexus 9":
                assert match(name, device).profile_id == DEFAULT_ID, (name, device)
    m = match("tegra", "google nexus 9")
    assert (m.kind, m.profile_id) == ("rule", "tegra-k1") and "gpu_figures.csv line 97" in m.via
    assert match("tegra", "HTC Nexus 9").profile_id == "tegra-k1"
    assert match("NVIDIA Tegra", "Nexus 9").profile_id == "tegra-k1"


def test_an_example_device_picks_only_a_configuration_it_ships() -> None:
    """With the example device as the device model, the answer is the string's own, or a profiled
    configuration whose devices name that device (never a bigger one on a guess)."""
    changed = 0
    for name, devices in names():
        alone = match(name)
        for device in devices:
            m = match(name, device)
            if m.profile_id == alone.profile_id:
                continue
            changed += 1
            assert m.kind in ("exact", "rule"), (name, device, m.via)
            assert m.profile is not None
            words = device.split("(")[0].strip()
            assert m.kind == "rule" or any(d.name.lower() in device or words in d.name.lower()
                                           for d in m.profile.devices), (name, device, m.profile_id)
    assert changed >= 3
