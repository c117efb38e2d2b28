"""The shipping-configurations table (device_profiles/shipping.toml) against what it cites: every
configuration is named on the line of ../shared/data (or the profile) its source gives, every Mali
configuration the shared data names is listed (or set aside as doubtful, with its reason), every
profiled configuration is listed, and a code name maps to a part only with sources that say so."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from device_profiles import get_profile, load_profiles
from device_profiles.matching import parse
from device_profiles.shipping import SHIPPING_FILE, ShippingTable, load_file, shipping

from .conftest import SHARED

_FILES = ("soc_table.csv", "gpu_figures.csv", "gpu_figures_fleet.csv", "gpu_clock_variants.csv")
# a Mali/Immortalis configuration as the shared files write it: "Mali-G57 MC2", "Mali-T880MP4",
# "Immortalis-G715 MC11", "Mali-G715 Immortalis MC11", "Mali-G715 (7 cores)", "Mali-T604 (MP4 ..."
_CONFIG = re.compile(r"(?:mali|immortalis)[\s\-]*([gt]\d{2,3})(?!\d)(?:[\s\-]*immortalis)?[\s\-]*"
                     r"(?:\(\s*)?(?:(?:mp|mc)\s*(\d{1,2})(?!\d)|(\d{1,2})[\s\-]*cores?\))",
                     re.IGNORECASE)


def _line(source: str) -> str:
    m = re.match(r"(\S+) line (\d+)$", source)
    assert m, source
    return (SHARED / "data" / m.group(1)).read_text().splitlines()[int(m.group(2)) - 1]


def _named(line: str) -> set[tuple[str, int]]:
    return {(m.group(1).lower(), int(m.group(2) or m.group(3))) for m in _CONFIG.finditer(line)}


def _model(profile_id: str) -> tuple[str, str] | None:
    p = get_profile(profile_id)
    keys = {(k.family, k.model) for k in (parse(s) for s in p.renderer_strings)
            if k is not None and k.family in ("mali", "powervr")}
    assert len(keys) <= 1, profile_id
    return next(iter(keys), None)


def test_every_configuration_is_named_where_its_source_says() -> None:
    table = shipping()
    for row in table.mali:
        for c in row.configurations:
            if c.source.startswith("profile "):
                pid = c.source.removeprefix("profile ")
                assert _model(pid) == ("mali", row.model) and get_profile(pid).core_count == c.cores
                continue
            line = _line(c.source)
            assert (row.model, c.cores) in _named(line), (row.model, c.cores, c.source)
            assert c.named.lower().replace(" ", "") in line.lower().replace(" ", ""), c
            assert c.immortalis == ("immortalis" in c.named.lower()), c
    for pv in table.powervr:
        if pv.source.startswith("profile "):
            pid = pv.source.removeprefix("profile ")
            assert _model(pid) == ("powervr", pv.model) and get_profile(pid).core_count == pv.clusters
        else:
            line = _line(pv.source).lower()
            assert pv.model in line and str(pv.clusters) in line, pv


def test_every_mali_configuration_of_the_shared_data_is_listed() -> None:
    """What the shared data names (its GPU columns and notes) is in the table, save the doubtful."""
    table = shipping()
    listed = {(m.model, c.cores) for m in table.mali for c in m.configurations}
    doubtful = {(d.model, d.cores) for d in table.doubtful}
    named: dict[tuple[str, int], str] = {}
    for name in _FILES:
        for no, line in enumerate((SHARED / "data" / name).read_text().splitlines(), start=1):
            for key in _named(line):
                named.setdefault(key, f"{name} line {no}")
    assert len(named) >= 40
    missing = {k: v for k, v in named.items() if k not in listed and k not in doubtful}
    assert not missing, missing
    for d in table.doubtful:  # a doubt names where it is doubted
        assert (d.model, d.cores) in named and d.reason


def test_every_profiled_configuration_is_listed() -> None:
    table = shipping()
    for p in load_profiles():
        key = _model(p.id) if p.renderer_strings else None
        if key is None or not p.core_count:
            continue
        family, model = key
        if family == "mali":
            row = table.mali_model(model)
            assert row is not None and p.core_count in {c.cores for c in row.configurations}, p.id
        elif family == "powervr":
            pv = table.powervr_model(model)
            assert pv is not None and pv.clusters == p.core_count, p.id


def test_code_names_map_to_a_part_only_with_their_sources() -> None:
    """A device's name for a code name is on the renderer-names line its source cites, and the part
    on a figures line naming that device."""
    names = (SHARED / "data" / "renderer_names_devices.txt").read_text().splitlines()
    for c in shipping().code_names:
        assert c.reason
        for d in c.devices:
            refs = dict(re.findall(r"(\S+\.(?:txt|csv)) line (\d+)", d.source))
            assert set(refs) == {"renderer_names_devices.txt", "gpu_figures.csv"}, d.source
            rn = names[int(refs["renderer_names_devices.txt"]) - 1].lower()
            assert re.search(c.pattern, rn.split("\t")[0]) and d.device_model in rn, (rn, d)
            fig = _line(f"gpu_figures.csv line {refs['gpu_figures.csv']}").lower()
            part = get_profile(d.profile)
            assert d.device_model in fig and part.name.lower().split()[-1] in fig, (fig, part.name)


@pytest.mark.parametrize(("old", "new", "message"), [
    # the G68 MP2 moved to 9 cores, after its MC4 and MP5
    ('{ cores = 2, source = "gpu_figures.csv line 444"', '{ cores = 9, source = "gpu_figures.csv line 444"',
     "strictly ascending"),
    ('source = "profile mali-g31mp2"', 'source = "somewhere"', "give '<file>.csv line <n>'"),
])
def test_a_malformed_table_is_refused(tmp_path: Path, old: str, new: str, message: str) -> None:
    text = SHIPPING_FILE.read_text()
    bad = text.replace(old, new, 1)
    assert bad != text
    path = tmp_path / "shipping.toml"
    path.write_text(bad)
    with pytest.raises(ValueError, match=re.escape(message)):
        load_file(path)
    assert isinstance(load_file(SHIPPING_FILE), ShippingTable)
