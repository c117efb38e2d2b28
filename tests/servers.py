"""The service tests' fixtures around the real servers of `service.testing` (`fidelity serve` on
loopback, on a fresh SQLite file or PostgreSQL database): keys, seeded databases, a report body."""

from __future__ import annotations

import http.cookiejar
import math
from functools import lru_cache

import httpx

# the runner and the PostgreSQL helpers are public (the benchmarks use them too); re-exported here
from service.testing import (  # noqa: F401
    FIDELITY,
    PG_ADMIN,
    Server,
    create_pg_database,
    drop_pg_database,
    free_port,
)

# The tests' one HTTP client. httpx's module functions (`httpx.get`) build a client per call and
# each client loads the CA bundle: about 60 ms here, paid by hundreds of calls in loops (480 in one
# race test: 30 s). One client, then: no keep-alive (each request a fresh loopback connection, as
# `httpx.get` made, so a server restarted or killed under a test leaves no stale connection) and no
# cookie kept (a login in one test must not carry into another's requests; a test that needs a
# session's cookies makes its own client or passes them per request with `httpx`).
HTTP = httpx.Client(limits=httpx.Limits(max_keepalive_connections=0),
                    cookies=http.cookiejar.CookieJar(http.cookiejar.DefaultCookiePolicy(allowed_domains=[])))

API_KEY = "test-key-0123456789"
ADMIN_TOKEN = "test-admin-token-0123456789"
DASHBOARD_TOKEN = "test-dashboard-token-0123456789"

# the request headers of each credential, as the tests send them
KEY = {"X-Api-Key": API_KEY}
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
DASH = {"Authorization": f"Bearer {DASHBOARD_TOKEN}"}


def base_env(**extra: str) -> dict[str, str]:
    env = {
        "FIDELITY_API_KEYS": f"{API_KEY},second-key",
        "FIDELITY_ADMIN_TOKEN": ADMIN_TOKEN,
        "FIDELITY_DASHBOARD_TOKEN": DASHBOARD_TOKEN,
        "FIDELITY_POLICY_MIN_INSTALLS": "4",
        "FIDELITY_POLICY_COOLDOWN_S": "0",
        "FIDELITY_RECOMPUTE_INTERVAL_S": "0",
        "FIDELITY_SETTINGS_CACHE_S": "0",
        # the policy's own tests see its steps at once; tests/test_rollouts_service.py stages them
        "FIDELITY_ROLLOUTS": "false",
        # arms drawn from a fixed secret: the same installs in the same arms at every run
        "FIDELITY_ARM_SECRET": "test-arm-secret",
        # the tests post many reports from few installs; tests/test_service_ingest.py sets real limits
        "FIDELITY_RATE_INSTALL_PER_H": "1e9",
        "FIDELITY_RATE_INSTALL_BURST": "1e9",
        # every test client is 127.0.0.1; tests/test_rollouts_attacks.py sets a real per-source limit
        "FIDELITY_RATE_SOURCE_PER_S": "0",
        # the access tests try many wrong tokens; tests/test_rollouts_attacks.py throttles them
        "FIDELITY_AUTH_FAILURES_PER_MIN": "0",
    }
    env.update(extra)
    return env


@lru_cache(maxsize=1)
def simulated_seeds() -> tuple:
    from service.seed import simulate_seeds

    return tuple(simulate_seeds(seed=0))


def seed_database(url: str) -> None:
    from service.db import make_engine, session_factory, upgrade
    from service.seed import write_seeds

    upgrade(url)
    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        write_seeds(s, list(simulated_seeds()), force=True)
    engine.dispose()


def histogram_for(avg_fps: float, duration_s: float) -> dict[str, list]:
    """A frame-time histogram consistent with `avg_fps` over `duration_s`: every frame in the
    bucket of the mean frame time (the service checks frames and mean against avg_fps)."""
    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

    counts = [0] * BUCKETS
    if avg_fps > 0:
        mean = 1000.0 / avg_fps
        i = max(k for k, e in enumerate(FRAME_TIME_EDGES_MS) if e <= mean)
        counts[i] = round(avg_fps * duration_s)
    return {"edges_ms": list(FRAME_TIME_EDGES_MS), "counts": counts}


def vitals_fields(target_fps: int, duration_s: float, slow_share: float) -> dict[str, object]:
    """The frame fields of a report whose sessions are known slow or not (Android vitals): a first
    minute on target (every frame in the target's bucket, carried apart), then `slow_share` of the
    later frames at 45 ms (slow at a 30 FPS target: over 34 ms) or 55 ms (at 60: over 50 ms) and
    the rest on target. avg_fps follows the frames."""
    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

    def bucket(ms: float) -> int:
        return max(k for k, e in enumerate(FRAME_TIME_EDGES_MS) if e <= ms)

    ok_ms, slow_ms = 1000.0 / target_fps, 45.0 if target_fps <= 30 else 55.0
    first_n = round(60_000 / ok_ms)
    after_n = round((duration_s - 60.0) * 1000.0 / (ok_ms * (1 - slow_share) + slow_ms * slow_share))
    slow_n = round(after_n * slow_share)
    first, whole = [0] * BUCKETS, [0] * BUCKETS
    first[bucket(ok_ms)] = first_n
    whole[bucket(ok_ms)] = first_n + after_n - slow_n
    whole[bucket(slow_ms)] += slow_n
    edges = list(FRAME_TIME_EDGES_MS)
    return {"avg_fps": round((first_n + after_n) / duration_s, 3), "duration_s": duration_s,
            "frame_time_histogram": {"edges_ms": edges, "counts": whole},
            "first_minute_histogram": {"edges_ms": edges, "counts": first}}


def served(url: str, gpu: str = "Adreno (TM) 530", app_version: str | None = None) -> dict:
    """What the server serves this GPU now (a report must say so)."""
    params = {"gpu": gpu, **({"app_version": app_version} if app_version else {})}
    r = HTTP.get(f"{url}/v1/settings", params=params, timeout=10)
    r.raise_for_status()
    return dict(r.json())


def session_report(session_id: str, served: dict | None = None, **over: object) -> dict[str, object]:
    """A plausible report of a 15-minute session on `served` settings (a `GET /v1/settings`
    answer; default: high at 30 FPS, version 1, only good for checks before plausibility), with
    `over` replacing fields; the histogram follows avg_fps and duration_s unless given."""
    sv = served or {"gpu": "Adreno (TM) 530", "tier": "high", "settings_version": 1, "target_fps": 30}
    target = int(sv["target_fps"])  # type: ignore[call-overload]
    body: dict[str, object] = {
        "session_id": session_id,
        "install_id": "install-1",
        "gpu": sv["gpu"],
        "device_model": "Samsung Galaxy S7 (Snapdragon 820)",
        "tier": sv["tier"],
        "settings_version": sv["settings_version"],
        "duration_s": 900.0,
        "avg_fps": round(target * 0.997, 2),
        "target_fps": target,
        "battery_start_pct": 90.0,
        "battery_end_pct": 84.0,
        "charging": False,
        "thermal": [{"t_s": 60.0, "headroom": 0.6, "status": 0}],
    }
    body.update(over)
    fps, duration = body["avg_fps"], body["duration_s"]
    if "frame_time_histogram" not in over:
        ok = all(isinstance(x, int | float) and math.isfinite(x) and 0 <= x < 1e6 for x in (fps, duration))
        body["frame_time_histogram"] = histogram_for(float(fps), float(duration)) if ok else {  # type: ignore[arg-type]
            "edges_ms": [0.0, 16.5, 34.0], "counts": [0, 10, 1]}
    return body


def set_settings(url: str, profile_id: str, tier: str, target_fps: int, app_version: str = "*",
                 reason: str = "test: set") -> int:
    """Give a GPU known settings (whatever the simulator seeded), as a new version; returns it."""
    from service import store
    from service.db import make_engine, session_factory

    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        version = store.change(s, profile_id, tier, target_fps, "seed", reason, app_version=app_version).version
    engine.dispose()
    return version


def reset_database(url: str) -> None:
    from sqlalchemy import delete

    from service import tables
    from service.db import make_engine, session_factory
    from service.seed import write_seeds

    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        for t in (tables.SessionReport, tables.SessionKey, tables.RollupDaily,
                  tables.InstallVote, tables.VersionEvidence, tables.SettingsChange, tables.GpuSettings):
            s.execute(delete(t))
        write_seeds(s, list(simulated_seeds()), force=True)
    engine.dispose()


def warm(url: str, gpu: str, installs: list[str] | tuple[str, ...], key: str = API_KEY) -> None:
    """Make `installs` known to the service on `gpu` (one short report each on the settings in
    force: too short for the policy's or a rollout's evidence): a rollout started afterwards may
    serve them its canary and count them; installs first seen during a rollout play control."""
    import uuid

    sv = served(url, gpu)
    tag = uuid.uuid4().hex[:8]  # a session of its own each time (the same install warms several GPUs)
    reports = [session_report(f"warm-{tag}-{k}", sv, install_id=i, duration_s=30.0, battery_end_pct=90.0)
               for k, i in enumerate(installs)]
    for k in range(0, len(reports), 500):
        r = HTTP.post(f"{url}/v1/analytics/sessions", json={"sessions": reports[k:k + 500]},
                       headers={"X-Api-Key": key}, timeout=60)
        r.raise_for_status()
