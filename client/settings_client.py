"""`SettingsClient`: the settings a game asks the service for at every start.

- One GET /v1/settings (gpu = GL_RENDERER, device_model, the install id) with If-None-Match: a
  304 costs a few bytes and keeps the cached body. The install id picks the install's arm of a
  staged rollout (without it the service answers control), so it is part of the request and of
  the cache's key: an arm's body and ETag are never served to another install.
- The last answer is cached on disk with its ETag; within `min_interval_s` of it no request is
  made at all (a game restarted ten times in a minute asks once), unless it is a rollout's canary
  arm: a reverted canary is back on control at its next start.
- Each attempt has a timeout; transport errors, 5xx, 408 and 429 are retried up to `max_attempts` times
  with exponential back-off and equal jitter (half the step fixed, half random, so a fleet that
  lost the server together does not come back together), at least any Retry-After.
- The whole fetch has a deadline (`deadline_s`): the game start waits for settings at most that
  long. No attempt starts, and no wait begins, that would end past it; a Retry-After longer than
  what is left falls back at once instead of sleeping (a server saying "come back in an hour"
  must not hold the game's first frame for an hour).
- After a failed fetch the back-off carries over to later starts (`retry_at` in the cache, at least
  the server's Retry-After, at most `RETRY_AFTER_MAX_S`): a game started while the service is down
  or shedding load falls back at once instead of asking again.
- Offline fallback: the last settings this install received, else the bundled defaults
  (`client/data/default_settings.json`, the lowest tier: never more than the weakest GPU gets).
- An OpenGL ES 2.0-only GPU gets a 200 with `"supported": false`, a `reason` and no tier: that is
  the service's answer, cached like any other (`Settings.supported` false), not a failure. A 200
  whose body cannot be read is not retried either (the same request gets the same body): the fetch
  falls back at once.

Clock, sleep, RNG and HTTP transport are injectable, so back-off timing is testable. The
language-neutral rules, with test vectors any port can run, are the docs' Client protocol page
(`docs/client-protocol.md`, `docs/protocol/vectors.json`).
"""

from __future__ import annotations

import json
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import httpx

from client.state_dir import atomic_write_json, install_id, read_json

BUNDLED_FILE = Path(__file__).with_name("data") / "default_settings.json"
CACHE_FILE = "settings.json"
RETRYABLE = {408, 429, 500, 502, 503, 504}  # 408: the headers came too slowly (a slow link)
# a Retry-After is honoured for later starts up to this (a bogus header must not disable fetching)
RETRY_AFTER_MAX_S = 24 * 3600.0

Source = Literal["server", "not-modified", "cache", "last-known", "bundled"]


@dataclass(frozen=True)
class RolloutArm:
    """The staged rollout an answer belongs to and this install's arm of it."""

    id: int
    arm: str  # "canary" (the candidate settings) or "control" (the settings in force)


def _canary(body: dict[str, Any]) -> bool:
    """Whether a cached answer is a rollout's canary arm: an experiment the service may revert at
    any look, after which its installs must be back on control at their next game start, so it is
    asked about every start (a 304 while it runs), not kept for `min_interval_s`."""
    ro = body.get("rollout")
    return isinstance(ro, dict) and ro.get("arm") == "canary"


@dataclass(frozen=True)
class Settings:
    tier: str | None  # None only when not `supported`
    target_fps: int | None  # None only when not `supported`
    settings_version: int
    knobs: dict[str, Any] = field(default_factory=dict)
    profile: str | None = None
    rollout: RolloutArm | None = None  # None: no rollout running for this GPU (or offline bundled)
    # where they came from: a fresh answer, a 304 on the cached one, the cache within the minimum
    # interval, the last known answer while the service is unreachable, or the bundled defaults
    source: Source = "bundled"
    error: str | None = None  # why the service was not used, when it was not
    supported: bool = True  # false: the game cannot run on this GPU (OpenGL ES 2.0 only)
    reason: str | None = None  # why it is not supported

    @property
    def offline(self) -> bool:
        return self.source in ("last-known", "bundled")


def bundled_defaults() -> Settings:
    doc = json.loads(BUNDLED_FILE.read_text())
    return Settings(tier=doc["tier"], target_fps=int(doc["target_fps"]),
                    settings_version=int(doc["settings_version"]), knobs=dict(doc["knobs"]),
                    source="bundled")


def backoff_s(attempt: int, base_s: float, cap_s: float, rng: random.Random) -> float:
    """Delay before retry `attempt` (0-based): min(cap, base x 2^attempt), half of it jittered."""
    step = min(cap_s, base_s * (2.0 ** attempt))
    return step / 2.0 + rng.uniform(0.0, step / 2.0)


def _retry_after_s(r: httpx.Response) -> float:
    try:
        return max(float(r.headers.get("retry-after", "0")), 0.0)
    except ValueError:  # an HTTP date: not worth parsing for a settings fetch
        return 0.0


class SettingsClient:
    def __init__(
        self,
        base_url: str | None,
        state_dir: str | Path,
        gpu: str,
        device_model: str,
        *,
        os_version: str | None = None,
        app_version: str | None = None,
        min_interval_s: float = 300.0,
        timeout_s: float = 3.0,
        deadline_s: float = 5.0,
        max_attempts: int = 3,
        backoff_base_s: float = 0.5,
        backoff_cap_s: float = 60.0,
        clock: Callable[[], float] = time.time,
        sleep: Callable[[float], None] = time.sleep,
        rng: random.Random | None = None,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/") if base_url else None
        self.state_dir = Path(state_dir)
        self.params = {"gpu": gpu, "device_model": device_model, "install_id": install_id(self.state_dir)}
        if os_version:
            self.params["os"] = os_version
        if app_version:
            self.params["app_version"] = app_version
        self.min_interval_s = min_interval_s
        self.timeout_s = timeout_s
        self.deadline_s = deadline_s
        self.max_attempts = max(1, max_attempts)
        self.backoff_base_s, self.backoff_cap_s = backoff_base_s, backoff_cap_s
        self.clock, self.sleep = clock, sleep
        self.rng = rng or random.Random()
        self.transport = transport
        self.requests = 0  # HTTP requests made by this client (tests and the timeline read it)

    @property
    def install_id(self) -> str:
        return self.params["install_id"]

    # -- the cache ------------------------------------------------------------------------
    @property
    def cache_path(self) -> Path:
        return self.state_dir / CACHE_FILE

    def _load(self) -> dict[str, Any]:
        doc = read_json(self.cache_path)
        # a cache of another GPU (a restored backup, a changed driver) or of another install (a
        # copied state folder: another arm's ETag) is not this device's
        if not isinstance(doc, dict) or doc.get("key") != self.params:
            return {"key": self.params}
        return doc

    def _save(self, doc: dict[str, Any]) -> None:
        atomic_write_json(self.cache_path, doc)

    @staticmethod
    def _settings(body: dict[str, Any], source: Source, error: str | None = None) -> Settings:
        ro = body.get("rollout")
        if body.get("supported", True) is False:  # no tier to parse: the service says so in words
            return Settings(tier=None, target_fps=None, settings_version=int(body.get("settings_version", 0)),
                            profile=body.get("profile"), source=source, error=error, supported=False,
                            reason=str(body.get("reason") or "this GPU is not supported"))
        return Settings(tier=str(body["tier"]), target_fps=int(body["target_fps"]),
                        settings_version=int(body["settings_version"]), knobs=dict(body.get("knobs", {})),
                        profile=body.get("profile"), source=source, error=error,
                        rollout=RolloutArm(int(ro["id"]), str(ro["arm"])) if isinstance(ro, dict) else None)

    def _fallback(self, doc: dict[str, Any], error: str) -> Settings:
        if isinstance(doc.get("body"), dict):
            return self._settings(doc["body"], "last-known", error)
        return replace(bundled_defaults(), error=error)

    # -- the fetch ------------------------------------------------------------------------
    def fetch(self) -> Settings:
        """The settings for this start; never raises for network or server trouble."""
        doc = self._load()
        now = self.clock()
        if self.base_url is None:
            return self._fallback(doc, "no server configured")
        body = doc.get("body")
        if (isinstance(body, dict) and now - float(doc.get("fetched_at", -1e18)) < self.min_interval_s
                and not _canary(body)):
            return self._settings(body, "cache")
        if now < float(doc.get("retry_at", 0.0)):
            return self._fallback(doc, f"backing off after {doc.get('failures', 0)} failed fetches")
        headers = {"If-None-Match": doc["etag"]} if isinstance(body, dict) and doc.get("etag") else {}
        error = "no attempt"
        retry_after = 0.0  # the longest Retry-After the server sent: kept for later starts too

        def left_s() -> float:  # of the fetch's deadline
            return self.deadline_s - (self.clock() - now)

        with httpx.Client(base_url=self.base_url, timeout=self.timeout_s, transport=self.transport) as http:
            for attempt in range(self.max_attempts):
                if left_s() <= 0.0:
                    error += f"; {self.deadline_s:g} s deadline reached"
                    break
                wait = 0.0
                try:
                    self.requests += 1
                    r = http.get("/v1/settings", params=self.params, headers=headers,
                                 timeout=min(self.timeout_s, left_s()))
                except httpx.TransportError as exc:
                    error = f"{type(exc).__name__}: {exc}"
                else:
                    if r.status_code == 304 and isinstance(body, dict):
                        doc.update(fetched_at=self.clock(), failures=0, retry_at=0.0)
                        self._save(doc)
                        return self._settings(body, "not-modified")
                    if r.status_code == 200:
                        try:
                            fresh = r.json()
                            result = self._settings(fresh, "server")
                        except (ValueError, KeyError, TypeError, AttributeError) as exc:
                            error = f"malformed settings: {exc!r}"
                            break  # the same request would get the same body
                        else:
                            self._save({"key": self.params, "body": fresh, "etag": r.headers.get("etag"),
                                        "fetched_at": self.clock(), "failures": 0, "retry_at": 0.0})
                            return result
                    else:
                        error = f"HTTP {r.status_code}"
                        if r.status_code not in RETRYABLE:  # our request is wrong: retrying repeats it
                            break
                        wait = _retry_after_s(r)
                        retry_after = max(retry_after, wait)
                if attempt + 1 < self.max_attempts:
                    pause = max(wait, backoff_s(attempt, self.backoff_base_s, self.backoff_cap_s, self.rng))
                    if pause >= left_s():  # the next try would start past the deadline: fall back now
                        error += f"; next try in {pause:.1f} s, past the {self.deadline_s:g} s deadline"
                        break
                    self.sleep(pause)
        failures = int(doc.get("failures", 0)) + 1
        later = backoff_s(failures + self.max_attempts - 1, self.backoff_base_s, self.backoff_cap_s, self.rng)
        doc.update(failures=failures, retry_at=self.clock() + min(max(later, retry_after), RETRY_AFTER_MAX_S))
        self._save(doc)
        return self._fallback(doc, error)
