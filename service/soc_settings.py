"""Per-SoC settings: one GPU in SoCs of different clocks and CPUs (issue 27, item 3).

The tier rule's answer for a GPU is for its profile as it is; the same GPU in another SoC
(`device_profiles.socs`: the SoC's GPU clock and single-core CPU score) can hold another tier or
target (Adreno 650 at 670 MHz in the Snapdragon 870 against 587 in the 865). `fidelity settings
seed` stores a row for a (GPU, SoC) only where the rule's answer at the SoC differs from the
GPU's (`soc_seeds`), and `GET /v1/settings` serves it to a device whose `device_model` names that
SoC or a phone with it (`socs.soc_of_device`).

Keying, without a schema change: a per-SoC row is an ordinary settings row whose profile id is
`<gpu profile>@<soc slug>` (`key`; '@' is in no profile id), so it has its own versions, history,
evidence and policy like any GPU's. Its version numbers are drawn from the GPU's own sequence
(`store.settings._next_version` counts the GPU's id and every `<gpu>@...` id), so a report's
(GPU, settings_version) still names exactly one thing served: ingest looks the version up under
the device's SoC key and under the GPU's (`ServiceState.served_for`), and files the session as
evidence of whichever served it.

What a device gets (`ServiceState.settings_key`):
- a `device_model` that resolves to a SoC shipping this GPU (the SoC table's `profile_id`), and a
  row stored for it: the SoC's row;
- otherwise (no device model, an unknown one, a SoC that ships another GPU, no row for the SoC,
  a GPU matched by family, default or scaling): the GPU's settings, never anything stronger;
- an admin pin on the GPU wins over its SoCs' rows: a pin is for every phone with that GPU.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from functools import lru_cache
from typing import Protocol

from device_profiles.socs import soc_of_device

SEP = "@"


class _InForce(Protocol):
    """What `row_to_serve` reads of the settings in force (`store.settings.Current`, which imports
    this module: a protocol keeps the two out of an import cycle)."""

    override: bool

# match kinds whose GPU is known as a profile: a family or default match is not that GPU, and a
# scaled one is served its sibling's settings
SOC_KINDS = frozenset({"exact", "rule"})


def slug(soc_name: str) -> str:
    """'Snapdragon 8+ Gen 1' -> 'snapdragon-8plus-gen-1'."""
    s = soc_name.lower().replace("+", "plus")
    return "-".join(re.findall(r"[a-z0-9]+", s))


def key(profile_id: str, soc_name: str) -> str:
    """The settings row id of `profile_id` in the SoC `soc_name`."""
    return f"{profile_id}{SEP}{slug(soc_name)}"


def gpu_of(settings_id: str) -> str:
    """The GPU profile id of a settings row id (itself for a GPU's row)."""
    return settings_id.split(SEP, 1)[0]


@lru_cache(maxsize=4096)  # device models are client strings: bounded, the same few thousand in a fleet
def soc_key(profile_id: str, device_model: str) -> tuple[str, str] | None:
    """(per-SoC row id, SoC name) a device could be served: `device_model` resolves to a SoC that
    ships `profile_id`'s GPU; else None (the GPU's own settings)."""
    if not device_model.strip():
        return None
    soc = soc_of_device(device_model)
    if soc is None or soc.profile_id != profile_id:
        return None
    return key(profile_id, soc.soc), soc.soc


def row_to_serve(settings_id: str, soc_row: str | None, peek: Callable[[str, str], _InForce | None],
                 release: str) -> str:
    """The settings row a device is served: its SoC's row (`soc_key`) where one is stored, unless
    the GPU's settings for the release are an admin pin; else the GPU's (`settings_id`). `peek`:
    the settings in force of a row id and release (`SettingsCache.peek`)."""
    if soc_row is None or peek(soc_row, release) is None:
        return settings_id
    gpu = peek(settings_id, release)
    return settings_id if gpu is not None and gpu.override else soc_row
