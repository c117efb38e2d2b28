"""Who may read the dashboard pages: one token, presented as `Authorization: Bearer` (scripts,
screenshots) or through the login form, which sets an HttpOnly cookie (people in a browser).

Why a token and not the open JSON's "nothing": the pages are what a studio bookmarks and shares,
so they get linked into chats and wikis; per-GPU FPS and battery figures and the settings
history are the studio's own data. One read token (`FIDELITY_DASHBOARD_TOKEN`, else the admin
token, so a fresh install needs no extra secret) keeps it simple; a read-only token means the
people who look every morning need not hold the admin token. The cookie carries no token: it is
an expiry and an HMAC of it keyed by the token (rotating the token logs everyone out), HttpOnly
(no script reads it), SameSite=Strict (no other site can ride on it, which also covers the login
and logout forms against cross-site posts), Secure over HTTPS, and scoped to the pages' path.

`PageAuth.require` is the one dependency the pages use: a service-wide dashboard token replaces
what `page_token` reads, and nothing else changes.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from urllib.parse import quote

from fastapi import HTTPException, Request
from pydantic_settings import BaseSettings, SettingsConfigDict

from service.config import ServiceSettings

PREFIX = "/dashboard"
COOKIE = "fidelity_dashboard"
SESSION_S = 12 * 3600  # a working day; then the form again
DISABLED = "the dashboard pages are disabled: set FIDELITY_DASHBOARD_TOKEN (or FIDELITY_ADMIN_TOKEN)"


class _DashboardToken(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FIDELITY_", extra="ignore")
    dashboard_token: str = ""


def page_token(cfg: ServiceSettings) -> str:
    """FIDELITY_DASHBOARD_TOKEN, else the admin token; empty = the pages are off."""
    own = getattr(cfg, "dashboard_token", None)  # once the service's settings carry it
    if own is None:
        own = _DashboardToken().dashboard_token
    return own or cfg.admin_token


def _eq(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode(), b.encode())


class PageAuth:
    def __init__(self, token: str) -> None:
        self.token = token

    @property
    def enabled(self) -> bool:
        return bool(self.token)

    def _sign(self, expires: int) -> str:
        msg = f"fidelity-dashboard:{expires}".encode()
        return hmac.new(self.token.encode(), msg, hashlib.sha256).hexdigest()

    def cookie_value(self, now: float | None = None) -> str:
        expires = int(now if now is not None else time.time()) + SESSION_S
        return f"{expires}.{self._sign(expires)}"

    def cookie_ok(self, value: str | None, now: float | None = None) -> bool:
        if not value or "." not in value:
            return False
        exp, sig = value.split(".", 1)
        if not exp.isdigit() or int(exp) < (now if now is not None else time.time()):
            return False
        return _eq(sig, self._sign(int(exp)))

    def token_ok(self, given: str) -> bool:
        return self.enabled and _eq(given, self.token)

    def require(self, request: Request) -> None:
        """The pages' dependency: a valid bearer token or login cookie, else the login form
        (which says so when no token is configured)."""
        header = request.headers.get("authorization")
        if header is not None:  # a script: no redirects, a plain status
            if not self.enabled:
                raise HTTPException(403, DISABLED)
            if not header.startswith("Bearer "):
                raise HTTPException(401, "expected a bearer token", headers={"WWW-Authenticate": "Bearer"})
            if not self.token_ok(header[7:]):
                raise HTTPException(403, "invalid dashboard token")
            return
        if self.enabled and self.cookie_ok(request.cookies.get(COOKIE)):
            return
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        raise HTTPException(303, "log in first", headers={"Location": f"{PREFIX}/login?next={quote(target)}"})


def safe_next(target: str | None) -> str:
    """Where to go after the login: only a page of the dashboard (never another host)."""
    if target and target.startswith(PREFIX) and not target.startswith("//") and "\\" not in target:
        return target
    return PREFIX
