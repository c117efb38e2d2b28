"""What the routers depend on: the service's state (settings, database, caches, tier ladder), a
database session, credentials (ingest key, admin token) and the GPU resolver. One module, as the
FastAPI full-stack template keeps its `deps`."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import date
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from device_profiles import Match, get_profile, load_profiles, match
from service import soc_settings, store
from service.config import ServiceSettings
from service.db import make_engine, read_only, session_factory
from service.fleet_limits import SharedFailures, SharedInstalls
from service.gpu_bounds import ReportGpu, report_gpu
from service.ingest import UNKNOWN_DISPLAY_HZ
from service.ladder import TierLadder
from service.ratelimit import (
    FailureLimiter,
    IPNetwork,
    RateLimiter,
    SourceLimiter,
    failed,
    networks,
    throttle_failures,
)
from service.rollouts.lifecycle import RolloutCache
from service.web.auth import COOKIE, PageAuth
from simulator.workload import game_workload

REPORT_GPU_CACHE = 4096
RESOLVED_MAX = 4096  # GPU strings and device models remembered by a worker


@dataclass
class ServiceState:
    cfg: ServiceSettings
    engine: Engine
    factory: sessionmaker[Session]
    cache: store.SettingsCache
    ladder: TierLadder
    profile_ids: frozenset[str]
    refresh_hz: dict[str, int]  # per profile: the fastest display of its devices
    limiter: RateLimiter
    partition_days: set[date] = field(default_factory=set)  # days this worker knows exist
    render_cache: Any = None  # the settings router's rendered bodies (routers/settings.py)
    rollouts: RolloutCache = field(default_factory=RolloutCache)  # running rollouts, with `cache`
    reader: sessionmaker[Session] | None = None  # read-only sessions (SQLite: never wait for a writer)
    sources: SourceLimiter | None = None  # the settings answer's per-source limit
    proxies: list[IPNetwork] = field(default_factory=list)  # trusted reverse proxies
    auth_failures: FailureLimiter | SharedFailures | None = None  # failed tokens and logins per source
    installs: SharedInstalls | None = None  # PostgreSQL: reports per install, across every process
    report_gpus: dict[tuple[str, str], ReportGpu] = field(default_factory=dict)  # per GPU string, bounded
    # resolve_gpu's answers: ingest resolves every report's GPU twice, and the resolver's own cache
    # sits behind a look-up of the profiles' folder (a Path per call: 50 us, 10 % of a batch)
    resolved: dict[tuple[str, str | None], tuple[str, str]] = field(default_factory=dict)
    ingest_slots: Any = None  # anyio.CapacityLimiter of cfg.ingest_concurrency (made in the event loop)

    @classmethod
    def build(cls, cfg: ServiceSettings) -> ServiceState:
        engine = make_engine(cfg.database_url, cfg.db_lock_timeout_s)
        factory = session_factory(engine)
        reader = session_factory(read_only(engine))
        profiles = load_profiles()
        # limits in memory are this process's share of the fleet's; on PostgreSQL the per-install
        # and failed-credential buckets are shared by every process (service.fleet_limits)
        share = cfg.limit_shares
        shared = engine.dialect.name == "postgresql"
        fail_rate = cfg.auth_failures_per_min / 60.0
        state = cls(cfg, engine, factory, store.SettingsCache(reader, cfg.settings_cache_s),
                    TierLadder.from_workload(game_workload(cfg.workload)), frozenset(p.id for p in profiles),
                    {p.id: max((d.refresh_hz for d in p.devices), default=60) for p in profiles},
                    RateLimiter(cfg.rate_install_per_h, cfg.rate_install_burst, cfg.rate_key_per_s / share,
                                cfg.rate_key_burst / share), reader=reader,
                    sources=SourceLimiter(cfg.rate_source_per_s / share, cfg.rate_source_burst / share),
                    proxies=networks(cfg.trusted_proxies),
                    auth_failures=(SharedFailures(engine, fail_rate, cfg.auth_failures_burst) if shared
                                   else FailureLimiter(fail_rate, cfg.auth_failures_burst)),
                    installs=SharedInstalls(cfg.rate_install_per_h, cfg.rate_install_burst) if shared else None)
        state.cache.also.append(state.rollouts.load)
        return state

    def display_hz(self, profile_id: str, kind: str) -> float:
        """The fastest display a report of this profile can come from: the profile's devices when
        the GPU string matched it exactly, else any phone's."""
        if kind == "exact":
            return float(self.refresh_hz.get(profile_id, UNKNOWN_DISPLAY_HZ))
        return float(UNKNOWN_DISPLAY_HZ)

    def match_gpu(self, gpu: str, device_model: str | None = None) -> Match:
        """device_profiles' one resolver (as the CLI and the simulator use it) for a GL_RENDERER
        string or a profile id."""
        return match(gpu, device_model or "")

    def exact_gpu(self, gpu: str) -> tuple[str, bool, str | None]:
        """(profile id, supported, why not) of a GPU named exactly, as the admin paths and the
        dashboard's `profile` name one: a profile id or a GL_RENDERER string that matches exactly. A
        family or default match would act on (or show) a GPU other than the one asked for: a 404."""
        if gpu in self.profile_ids:
            prof = get_profile(gpu)
            return gpu, prof.supported, prof.unsupported_reason
        m = self.match_gpu(gpu)
        if m.kind != "exact":
            raise HTTPException(404, f"{gpu!r} names no GPU profile exactly ({m.kind} match: {m.profile_id}); "
                                     "use a profile id (GET /v1/admin/gpus) or an exact GL_RENDERER string")
        return m.profile_id, m.supported, m.reason

    def resolve_gpu(self, gpu: str, device_model: str | None = None) -> tuple[str, str]:
        """(profile id, how it matched) for a GL_RENDERER string or a profile id: the profile whose
        stored settings are served for it (a profile derived at match time is served, and judged
        by, the settings of the profile it was derived from), so that a report's settings_version
        is checked against, and counts as evidence for, the settings it was actually served."""
        if gpu in self.profile_ids:
            return gpu, "exact"
        key = (gpu, device_model)
        hit = self.resolved.get(key)
        if hit is not None:
            return hit
        m = self.match_gpu(gpu, device_model)
        out = (m.settings_profile or m.profile_id), m.kind
        if len(self.resolved) >= RESOLVED_MAX:  # client strings: bounded (a flood of made-up ones)
            self.resolved.clear()
        self.resolved[key] = out
        return out

    def soc_row(self, settings_id: str, kind: str, device_model: str | None) -> tuple[str, str] | None:
        """(row id, SoC name) of the per-SoC settings row a device of this GPU could be served
        (`service.soc_settings`): its device model names a SoC shipping the GPU it matched as a
        profile; else None."""
        if kind not in soc_settings.SOC_KINDS or not device_model:
            return None
        return soc_settings.soc_key(settings_id, device_model)

    def report_gpu(self, gpu: str, device_model: str | None = None) -> ReportGpu:
        """What ingest may believe of a report's GPU string (`service.gpu_bounds`): whose evidence
        it is, how fast it can run, or why no phone has it. Cached per string: a fleet has a few
        thousand, and an attacker's invented ones only evict each other (the cache is cleared
        when full)."""
        key = (gpu, device_model or "")
        got = self.report_gpus.get(key)
        if got is None:
            settings_id, kind = self.resolve_gpu(gpu, device_model)
            m = None if gpu in self.profile_ids else self.match_gpu(gpu, device_model)
            got = report_gpu(m, gpu if m is None else m.profile_id, settings_id, kind, self.ladder.workload)
            if len(self.report_gpus) >= REPORT_GPU_CACHE:
                self.report_gpus.clear()
            self.report_gpus[key] = got
        return got


async def get_state(request: Request) -> ServiceState:
    # async (as `require_api_key`): FastAPI runs a sync dependency in the thread pool, a hand-off
    # to another thread and back for a dictionary read
    return request.app.state.service  # type: ignore[no-any-return]


State = Annotated[ServiceState, Depends(get_state)]


def db_session(state: State) -> Iterator[Session]:
    """A read-only session (the GET routes')."""
    with (state.reader or state.factory)() as s:
        yield s


DbSession = Annotated[Session, Depends(db_session)]

api_key_header = APIKeyHeader(
    name="X-Api-Key", auto_error=False, scheme_name="ApiKey",
    description="Ingest key (one of FIDELITY_API_KEYS). It ships inside every copy of the game, so "
    "it identifies the game, not a trusted party: reports are checked for plausibility regardless.")
admin_bearer = HTTPBearer(
    auto_error=False, scheme_name="AdminToken",
    description="`Authorization: Bearer <FIDELITY_ADMIN_TOKEN>`: the admin paths.")
reader_bearer = HTTPBearer(
    auto_error=False, scheme_name="DashboardToken",
    description="`Authorization: Bearer <FIDELITY_DASHBOARD_TOKEN>` (or the admin token): the dashboard.")


def _const_eq(given: str, expected: str) -> bool:
    return hmac.compare_digest(given.encode(), expected.encode())


async def require_api_key(state: State, key: Annotated[str | None, Security(api_key_header)]) -> str:
    """The key the request was made with (rate limits are kept per key)."""
    if not state.cfg.api_keys:
        raise HTTPException(403, "ingest is disabled: no API keys are configured (set FIDELITY_API_KEYS)")
    if not key:
        raise HTTPException(401, "missing X-Api-Key header")
    for k in state.cfg.api_keys:
        if _const_eq(key, k):
            return k
    raise HTTPException(403, "invalid API key")


def _bearer(creds: HTTPAuthorizationCredentials | None) -> str:
    if creds is None or creds.scheme.lower() != "bearer" or not creds.credentials:
        raise HTTPException(401, "missing bearer token", headers={"WWW-Authenticate": "Bearer"})
    return creds.credentials


def require_admin(state: State, request: Request,
                  creds: Annotated[HTTPAuthorizationCredentials | None, Security(admin_bearer)]) -> None:
    if not state.cfg.admin_token:
        raise HTTPException(403, "admin is disabled: set FIDELITY_ADMIN_TOKEN")
    src = throttle_failures(request)
    if not _const_eq(_bearer(creds), state.cfg.admin_token):
        failed(request, src)
        raise HTTPException(403, "invalid admin token")


def require_reader(state: State, request: Request,
                   creds: Annotated[HTTPAuthorizationCredentials | None, Security(reader_bearer)]) -> None:
    """The dashboard shows every GPU's settings history and statistics: a read token, or admin, or
    the dashboard pages' login cookie (signed by those tokens: `service.web.auth`), so that the
    pages' link to this JSON works for whoever is logged in to them."""
    tokens = [t for t in (state.cfg.dashboard_token, state.cfg.admin_token) if t]
    if not tokens:
        raise HTTPException(403, "the dashboard is disabled: set FIDELITY_DASHBOARD_TOKEN "
                                 "(or FIDELITY_ADMIN_TOKEN)")
    if creds is None and PageAuth(tuple(tokens), state.factory).cookie_ok(request.cookies.get(COOKIE)):
        return
    src = throttle_failures(request)
    given = _bearer(creds)
    if not any(_const_eq(given, t) for t in tokens):
        failed(request, src)
        raise HTTPException(403, "invalid dashboard token")
