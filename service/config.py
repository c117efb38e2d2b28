"""Service settings, from the environment (FIDELITY_*) through pydantic-settings."""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///fidelity.sqlite3"


class ServiceSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FIDELITY_", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated keys accepted for ingest; none = refused"
    )
    admin_token: str = Field("", description="bearer token of the admin endpoints; empty = disabled")
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    max_body_bytes: int = 2_000_000
    max_batch: int = 1000
    settings_cache_s: float = Field(2.0, description="how stale a worker's settings may be")
    recompute_interval_s: float = Field(600.0, description="periodic policy run; 0 = off")

    # policy thresholds
    policy_min_sessions: int = 20
    policy_margin: float = 1.3  # FPS the tier must hold over the target (the talk's 30 %)
    policy_miss_fraction: float = 0.4  # share of sessions missing it that steps a tier down
    policy_max_drain_pct_per_h: float = 50.0  # mean battery drain that steps a tier down
    policy_up_fraction: float = 0.8  # share of sessions with room for the next tier to step up
    policy_up_slack: float = 1.12  # extra margin a step up needs (as the fidelity governor's)
    policy_up_min_session_s: float = 900.0  # only sessions this long prove sustained headroom
    policy_up_min_sessions_factor: float = 2.0  # stepping up needs this many times more sessions
    policy_cooldown_s: float = 3600.0  # minimum time between two changes of one GPU

    @field_validator("api_keys", "cors_origins", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str):
            return [k.strip() for k in v.split(",") if k.strip()]
        return v


@lru_cache(maxsize=1)
def get_settings() -> ServiceSettings:
    return ServiceSettings()
