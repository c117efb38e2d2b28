"""Service settings, from the environment (FIDELITY_*) through pydantic-settings."""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from simulator.workload import DEFAULT_GAME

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
    db_lock_timeout_s: float = Field(
        30.0, gt=0, description="longest a write waits for a lock (SQLite: the database's write lock; "
        "PostgreSQL: ingest's row and table locks); then 503 with Retry-After")
    settings_cache_s: float = Field(2.0, description="how stale a worker's settings may be before a request "
                                    "starts their reload (in the background: requests are answered from the "
                                    "settings loaded meanwhile); 0: every request waits for a reload")
    recompute_interval_s: float = Field(600.0, description="periodic policy run; 0 = off")
    workload: str = Field(DEFAULT_GAME, description="the game's tier table (FIDELITY_WORKLOAD): a game "
                          "name (`arena-anchored`, the simulator's default game; `arena`, the "
                          "renderer's measurement) or a workload file (.toml, `fidelity workload "
                          "export`/`fit`); the policy, seeding and the pages cost tiers by it")

    # ingest: plausibility and rate limits (service.ingest, service.ratelimit)
    min_report_s: float = Field(1.0, description="shortest session a report may describe, s")
    max_session_s: float = Field(4 * 3600.0, gt=0, description="longest session a report may describe, s")
    max_drain_pct_per_h: float = Field(150.0, description="fastest plausible battery drain, %/h")
    drain_min_session_s: float = Field(
        300.0, description="shortest session whose battery drain is used (whole-percent gauges)")
    rate_install_per_h: float = Field(60.0, description="reports per hour one install may post")
    rate_install_burst: float = Field(120.0, description="reports one install may post at once")
    rate_key_per_s: float = Field(2000.0, description="reports per second under one ingest key")
    rate_key_burst: float = Field(50000.0, description="reports one ingest key may post at once")
    rate_source_per_s: float = Field(
        20.0, ge=0.0, description="settings requests per second one source address may make; 0 = off "
        "(a game start asks once; a carrier NAT puts many players behind one address: the burst covers them)")
    rate_source_burst: float = Field(200.0, gt=0.0, description="settings requests one source may make at once")
    replicas: int = Field(1, ge=1, description="replicas (groups of server processes) sharing one database "
                          "behind one proxy: the per-source settings limit and the per-key limit are "
                          "each process's share of the fleet's (service.fleet_limits)")
    workers: int = Field(1, ge=1, description="worker processes per replica (`fidelity serve --workers` "
                         "sets it)")
    trusted_proxies: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated addresses or CIDR ranges of reverse proxies "
        "whose forwarding header names the source (none: the peer address is the source)")
    trusted_proxy_header: str = Field("X-Forwarded-For", description="the header trusted proxies name the "
                                      "client in (X-Forwarded-For layout: the proxy appends the peer)")
    auth_failures_burst: float = Field(10.0, gt=0, description="failed tokens or logins one source "
                                       "address may make at once; then 429 until one more is allowed")
    auth_failures_per_min: float = Field(2.0, ge=0, description="failed tokens or logins allowed per "
                                         "minute and source after the burst; 0 = no throttle")
    require_started_at: bool = Field(
        False, description="refuse reports without started_at (422); off (deprecated): accepted, but a "
        "replay after the raw retention is then stored as new")
    ingest_concurrency: int = Field(
        2, ge=1, description="ingest batches one worker process works on at once (each in a thread, "
        "holding a database connection); more wait their turn. A batch is mostly Python (the GIL): "
        "two overlap one's database round trips with the other's checks, and more only switch "
        "between threads and queue on the rows every batch adds to")
    rollups_at_ingest: bool = Field(
        True, description="maintain rollups at ingest; off: raw rows only, then `analytics rebuild`")

    # retention (service.store.partitions)
    raw_retention_days: int = Field(30, ge=1, description="days raw reports are kept; rollups stay")
    partitions_ahead_days: int = Field(7, ge=1, description="PostgreSQL: daily partitions made ahead")
    maintenance_interval_s: float = Field(3600.0, description="partitions and retention; 0 = off")
    maintenance_batch: int = Field(5000, ge=1, description="rows (keys, raw rows, expired installs) "
                                   "per maintenance transaction: ingest waits at most for one")

    # access (service.deps, service.http_protocol)
    dashboard_token: str = Field("", description="bearer token that may read the dashboard "
                                 "(the admin token may too); empty = admin token only")
    max_header_bytes: int = Field(16384, description="request line and headers; more = 431")
    header_timeout_s: float = Field(10.0, description="time to send the request line and headers")
    body_timeout_s: float = Field(60.0, description="time to send a request's whole body after its "
                                  "headers (a 2 MB batch on a slow 3G link: about 30 s); more = 408")
    max_connections: int = Field(0, ge=0, description="open connections per worker process; at the "
                                 "bound the oldest one still sending its request makes room (503); "
                                 "0 = the descriptor limit less 100")

    # policy thresholds (after changing those marked *, run `fidelity analytics rebuild`)
    policy_min_installs: int = Field(20, description="distinct installs before a GPU is judged")
    policy_min_session_s: float = Field(60.0, description="* shortest session the policy counts, s")
    policy_margin: float = 1.3  # * FPS the tier must hold over the target (the talk's 30 %)
    policy_miss_fraction: float = 0.4  # share of installs whose median session missed: step down
    policy_max_drain_pct_per_h: float = 50.0  # * median install drain over this: step down
    policy_up_fraction: float = 0.8  # share of installs with room for the next tier to step up
    policy_up_slack: float = 1.12  # * extra margin a step up needs (as the fidelity governor's)
    policy_up_min_session_s: float = 900.0  # * only sessions this long prove sustained headroom
    policy_up_min_sessions_factor: float = 2.0  # a step up needs this x min_installs long sessions
    policy_up_min_long_share: float = 0.5  # ... and installs with long sessions this share of all
    policy_cooldown_s: float = 3600.0  # minimum time between two changes of one GPU and release
    policy_hysteresis_s: float = Field(
        7 * 86400.0, description="after a step down, stepping back up needs stronger evidence "
        "for this long (then the ordinary thresholds again)")
    policy_hysteresis_up_fraction: float = 0.95  # share of installs with room, within it
    policy_hysteresis_installs_factor: float = 2.0  # x the installs a step up needs, within it

    # staged rollouts (service.rollouts)
    rollouts: bool = Field(True, description="every policy change is a staged rollout; off: applied "
                           "at once (the history says so)")
    rollout_plan: str = Field("", description="JSON of the default rollout plan's fields "
                              "(service.rollouts.plan.RolloutPlan); empty = its defaults")
    arm_secret: str = Field(
        "", description="derive each rollout's arm key from this secret (HMAC of the rollout id) "
        "instead of drawing it at random: the same arms on a replay of the same history (tests, "
        "an investigation); keep it secret: whoever knows it can compute every install's arm")
    rollout_retry_s: float = Field(
        7 * 86400.0, description="a reverted change is not proposed again for this long after its "
        "revert, doubled for each earlier revert of the same change (GPU, release, tier), up to 64x")

    @property
    def limit_shares(self) -> int:
        """Processes that share the fleet's in-memory limits: each keeps 1 / this of each."""
        return self.replicas * self.workers

    @field_validator("rollout_plan")
    @classmethod
    def _plan(cls, v: str) -> str:
        # parsed here, not only when the policy first wants a change: a typo would otherwise start
        # a server whose every rollout (and policy run) fails later with a 500
        if v:
            from pydantic import ValidationError

            from service.rollouts.plan import RolloutPlan  # lazily: numpy and scipy behind it

            try:
                RolloutPlan.model_validate_json(v)
            except ValidationError as exc:
                raise ValueError("FIDELITY_ROLLOUT_PLAN is not a rollout plan: " + "; ".join(
                    f"{'.'.join(map(str, e['loc'])) or 'plan'}: {e['msg']}" for e in exc.errors())) from None
        return v

    @field_validator("trusted_proxies")
    @classmethod
    def _networks(cls, v: list[str]) -> list[str]:
        from service.ratelimit import networks

        try:
            networks(v)
        except ValueError as exc:
            raise ValueError(f"FIDELITY_TRUSTED_PROXIES: {exc}") from None
        return v

    @field_validator("api_keys", "cors_origins", "trusted_proxies", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str):
            return [k.strip() for k in v.split(",") if k.strip()]
        return v


@lru_cache(maxsize=1)
def get_settings() -> ServiceSettings:
    return ServiceSettings()
