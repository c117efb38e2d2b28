"""Lumped thermal model: an RC node for the SoC (die + package) and one for the skin/chassis.

    C_s dT_s/dt = P_soc - (T_s - T_k) / R_sk
    C_k dT_k/dt = (T_s - T_k) / R_sk + P_display - (T_k - T_amb) / R_ka

The OS thermal governor drops one DVFS step at most once a second while T_s is above the
throttle threshold, and gives one back at most every two seconds once T_s is `hysteresis` below
it. The network is fitted per profile so that, at ambient 25 C and full GPU load under a heavy
reference load (GFXBench Manhattan 3.1, like the published figures), the steady state sustains the
published sustained/peak ratio (or the family default). A lighter game then runs cooler.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from device_profiles.model import GpuProfile

REFERENCE_AMBIENT_C = 25.0
SOC_SHARE = 0.7  # R_sk / (R_sk + R_ka): most of the die-to-air drop is die to skin
THROTTLE_DOWN_S = 1.0
THROTTLE_UP_S = 2.0


@dataclass(frozen=True)
class ThermalParams:
    r_sk: float  # K/W die -> skin
    r_ka: float  # K/W skin -> ambient
    c_s: float  # J/K
    c_k: float  # J/K
    throttle_c: float
    hysteresis_c: float
    sustained_ratio: float  # the ratio the fit aimed for
    basis: str


def sustained_target(profile: GpuProfile) -> tuple[float, str]:
    """The sustained/peak ratio to reproduce: the published figures' mean, else the default."""
    if profile.sustained:
        ratios = [s.ratio for s in profile.sustained]
        return float(np.mean(ratios)), "mean of the profile's sustained-performance figures"
    return profile.thermal.family_sustained_ratio, "family default: " + profile.thermal.basis


def fit_resistance(
    throttle_c: float, hysteresis_c: float, p_soc_sustained: float, p_display: float, throttled: bool
) -> float:
    """Total R (K/W) whose steady state puts the die where the OS governor settles."""
    # a throttling device hovers in the hysteresis band; a non-throttling one stays clear below it
    t_die = throttle_c - hysteresis_c / 2 if throttled else throttle_c - hysteresis_c - 2.0
    rise = t_die - REFERENCE_AMBIENT_C
    per_r = (1.0 - SOC_SHARE) * (p_soc_sustained + p_display) + SOC_SHARE * p_soc_sustained
    return rise / per_r


def make_params(profile: GpuProfile, r_total: float, ratio: float, basis: str) -> ThermalParams:
    r_sk = SOC_SHARE * r_total
    r_ka = (1.0 - SOC_SHARE) * r_total
    t = profile.thermal
    return ThermalParams(
        r_sk=r_sk,
        r_ka=r_ka,
        c_s=t.soc_tau_s / r_sk,
        c_k=t.skin_tau_s / r_ka,
        throttle_c=t.throttle_c,
        hysteresis_c=t.hysteresis_c,
        sustained_ratio=ratio,
        basis=basis,
    )
