"""Device profiles: one sourced data file per mobile GPU, and the one GL_RENDERER resolver."""

from device_profiles.matching import Match, match
from device_profiles.model import GpuProfile
from device_profiles.store import default_profile, get_profile, load_profiles

__all__ = ["GpuProfile", "Match", "default_profile", "get_profile", "load_profiles", "match"]
