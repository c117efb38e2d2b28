"""The on-disk cache of the validated profiles (device_profiles/profile_cache.py): the profiles it
gives are the files' own, a changed file or model is never served from it, and a cache that cannot
be written or read is no cache, never an error. What it saves is timed by bench/cli_startup.py."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from device_profiles import model, profile_cache, shipping, store
from device_profiles.store import DATA_DIR, clear_cache, load_profiles

FIDELITY = str(Path(sys.executable).with_name("fidelity"))


@pytest.fixture
def cache_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    home = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    clear_cache()
    yield home / "fidelity" / "profiles"
    clear_cache()


def _no_toml(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: Any, **__: Any) -> Any:
        raise AssertionError("parsed a TOML file although the cache holds it")

    monkeypatch.setattr(store.tomllib, "loads", refuse)


def test_a_second_load_is_the_cache_and_gives_the_same_profiles(
        cache_home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    first = load_profiles()
    (written,) = cache_home.glob("profiles-*.pickle")
    clear_cache()
    _no_toml(monkeypatch)
    second = load_profiles()
    assert second == first and second is not first
    assert [p.model_dump() for p in second] == [p.model_dump() for p in first]
    assert list(cache_home.glob("profiles-*.pickle")) == [written]


def test_the_cache_holds_what_the_files_validate_to(cache_home: Path) -> None:
    load_profiles()
    (written,) = cache_home.glob("profiles-*.pickle")
    cached = pickle.loads(written.read_bytes())
    paths = sorted(DATA_DIR.glob("*.toml"))
    assert cached == tuple(store.load_file(p) for p in paths)


def test_changed_code_or_versions_are_a_new_key(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    code = tmp_path / "model.py"
    code.write_bytes(Path(model.__file__).read_bytes())
    names, blobs = ["a.toml"], [b"x = 1"]
    keys = {profile_cache.key("profiles", names, blobs, [code])}
    code.write_bytes(code.read_bytes() + b"\n# changed\n")
    keys.add(profile_cache.key("profiles", names, blobs, [code]))
    keys.add(profile_cache.key("shipping", names, blobs, [code]))
    keys.add(profile_cache.key("profiles", ["b.toml"], blobs, [code]))
    keys.add(profile_cache.key("profiles", names, [b"x = 2"], [code]))
    monkeypatch.setattr(profile_cache.pydantic, "VERSION", "0.0")
    keys.add(profile_cache.key("profiles", names, [b"x = 2"], [code]))
    assert len(keys) == 6


def test_the_shipping_table_is_cached_alike(cache_home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    shipping.shipping.cache_clear()
    try:
        first = shipping.shipping()
        (written,) = cache_home.glob("shipping-*.pickle")
        assert pickle.loads(written.read_bytes()) == first == shipping.load_file(shipping.SHIPPING_FILE)
        shipping.shipping.cache_clear()
        with monkeypatch.context() as m:
            m.setattr(shipping.tomllib, "loads", lambda *_: pytest.fail("parsed although cached"))
            assert shipping.shipping() == first
        written.write_bytes(pickle.dumps(first.mali))  # not a table: not believed
        shipping.shipping.cache_clear()
        assert shipping.shipping() == first
        assert pickle.loads(written.read_bytes()) == first
    finally:
        shipping.shipping.cache_clear()


def test_a_changed_copy_is_never_served_from_the_cache(
        cache_home: Path, profiles_copy: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = {p.id: p for p in load_profiles()}
    path = profiles_copy / "adreno-330.toml"
    text = path.read_text()
    old = f'name = "{before["adreno-330"].name}"'
    assert old in text
    path.write_text(text.replace(old, 'name = "Renamed Adreno 330"'))
    clear_cache()
    after = {p.id: p for p in load_profiles()}
    assert after["adreno-330"].name == "Renamed Adreno 330"
    assert len(list(cache_home.glob("profiles-*.pickle"))) == 2
    # a file removed is a new key too
    (profiles_copy / "adreno-302.toml").unlink()
    clear_cache()
    assert "adreno-302" not in {p.id for p in load_profiles()}
    # and the copy as it was comes back from its own entry, the file's bytes the key
    path.write_text(text)
    (profiles_copy / "adreno-302.toml").write_bytes((DATA_DIR / "adreno-302.toml").read_bytes())
    clear_cache()
    _no_toml(monkeypatch)
    assert {p.id: p for p in load_profiles()} == before


def test_a_broken_or_foreign_cache_file_is_not_believed(cache_home: Path) -> None:
    first = load_profiles()
    (written,) = cache_home.glob("profiles-*.pickle")
    for foreign in (b"not a pickle", written.read_bytes()[:1000], pickle.dumps(first[:-1]),
                    pickle.dumps([p.model_dump() for p in first]), pickle.dumps(tuple(reversed(first)))):
        written.write_bytes(foreign)
        clear_cache()
        assert load_profiles() == first
        assert pickle.loads(written.read_bytes()) == first  # rewritten from the files


def test_no_writable_cache_folder_is_no_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # fidelity/profiles cannot be made under it
    clear_cache()
    try:
        assert len(load_profiles()) == len(list(DATA_DIR.glob("*.toml")))
    finally:
        clear_cache()
    assert blocker.read_text() == ""


def test_old_entries_are_pruned(cache_home: Path) -> None:
    cache_home.mkdir(parents=True)
    for i in range(profile_cache.KEEP + 5):
        (cache_home / f"profiles-old{i:02d}.pickle").write_text("{}")
    load_profiles()
    assert len(list(cache_home.glob("profiles-*.pickle"))) == profile_cache.KEEP


def test_the_cli_answers_alike_with_and_without_a_cache(tmp_path: Path) -> None:
    strings = ["Adreno (TM) 330", "Mali-G76", "Mali-G76 MC10", "PowerVR Rogue GE8320", "Apple A15 GPU",
               "junk", "ANGLE (Qualcomm, Adreno (TM) 640, OpenGL ES 3.2)"]
    args = [FIDELITY, "devices", "--json"] + [a for s in strings for a in ("--match", s)]
    outs = []
    for _ in range(2):  # the first run parses the files and writes the cache, the second reads it
        env = {"PATH": "/usr/bin:/bin", "XDG_CACHE_HOME": str(tmp_path / "xdg"), "HOME": str(tmp_path)}
        proc = subprocess.run(args, capture_output=True, text=True, env=env, check=True)
        outs.append(proc.stdout)
    assert len(list((tmp_path / "xdg" / "fidelity" / "profiles").glob("profiles-*.pickle"))) == 1
    assert outs[0] == outs[1] and len(json.loads(outs[0])) == len(strings)


def test_no_home_is_no_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    """The Docker image's `nobody`: no XDG_CACHE_HOME and no home directory to put a cache in."""

    def no_home() -> Path:
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    assert profile_cache.cache_dir() is None
    clear_cache()
    try:
        assert len(load_profiles()) == len(list(DATA_DIR.glob("*.toml")))
    finally:
        clear_cache()
