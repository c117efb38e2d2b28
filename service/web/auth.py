"""Who may read the dashboard pages: the tokens that read `GET /v1/dashboard` (the dashboard token,
or the admin token: `service.deps.require_reader`), presented as `Authorization: Bearer` (scripts,
screenshots) or through the login form, which sets an HttpOnly cookie (people in a browser).

Why a token and not the open JSON's "nothing": the pages are what a studio bookmarks and shares,
so they get linked into chats and wikis; per-GPU FPS and battery figures and the settings
history are the studio's own data. The same tokens as the JSON, so that whoever may read one may
read the other: a read-only token (`FIDELITY_DASHBOARD_TOKEN`) means the people who look every
morning need not hold the admin token, and the admin token opens everything it opens in the API.
The cookie carries no token: it is the principal who logged in (a digest of the token it used,
not the token), that principal's login epoch, an expiry, and an HMAC of them keyed by every
reader token (rotating either logs everyone out). The server refuses a cookie whose expiry is
further ahead than one session (`SESSION_S`), whatever its signature says, and one whose epoch is
not the principal's epoch stored in the database (`auth_epochs`): a logout raises it, so it
revokes every cookie of that token on every replica (the tokens are shared, so "every browser
logged in with the dashboard token" is the finest unit there is; per-person sessions would need
per-person credentials). The cookie is HttpOnly (no script reads it), SameSite=Strict (no other site
can ride on it, which also covers the login and logout forms against cross-site posts), Secure over
HTTPS, and scoped to the pages' path and to `/v1/dashboard`, whose JSON the pages link to (its
reader check accepts the cookie as it accepts the tokens).

`PageAuth.require` is the one dependency the pages use.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from urllib.parse import quote

from fastapi import HTTPException, Request
from sqlalchemy.orm import Session, sessionmaker

from service.config import ServiceSettings
from service.ratelimit import failed, throttle_failures
from service.store import auth as auth_store

PREFIX = "/dashboard"
JSON_PATH = "/v1/dashboard"  # the JSON the pages link to: the cookie opens it too
COOKIE = "fidelity_dashboard"
COOKIE_PATHS = (PREFIX, JSON_PATH)
SESSION_S = 12 * 3600  # a working day; then the form again
DISABLED = "the dashboard pages are disabled: set FIDELITY_DASHBOARD_TOKEN (or FIDELITY_ADMIN_TOKEN)"


def reader_tokens(cfg: ServiceSettings) -> tuple[str, ...]:
    """The tokens that may read the dashboard, as `service.deps.require_reader` takes them: the
    dashboard token and the admin token (either may be unset); none = the pages are off."""
    return tuple(t for t in (cfg.dashboard_token, cfg.admin_token) if t)


def page_token(cfg: ServiceSettings) -> str:
    """The token a tool of ours logs in with: the dashboard token, else the admin token."""
    tokens = reader_tokens(cfg)
    return tokens[0] if tokens else ""


def _eq(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode(), b.encode())


def principal(token: str) -> str:
    """Who logged in, as the cookie and `auth_epochs` name it: a digest of the token, never it."""
    return "k" + hashlib.sha256(f"fidelity-principal:{token}".encode()).hexdigest()[:15]


class PageAuth:
    """`factory`: the database the login epochs are in (None: every epoch is 0, nothing revokes:
    for checks that have no database)."""

    def __init__(self, tokens: str | tuple[str, ...], factory: sessionmaker[Session] | None = None) -> None:
        self.tokens = tuple(t for t in ((tokens,) if isinstance(tokens, str) else tokens) if t)
        self.principals = {principal(t) for t in self.tokens}
        self.factory = factory

    @property
    def enabled(self) -> bool:
        return bool(self.tokens)

    def _sign(self, who: str, epoch: int, expires: int) -> str:
        msg = f"fidelity-dashboard:{who}:{epoch}:{expires}".encode()
        key = "\x1f".join(self.tokens).encode()
        return hmac.new(key, msg, hashlib.sha256).hexdigest()

    def epoch(self, who: str) -> int:
        if self.factory is None:
            return 0
        with self.factory() as s:
            return auth_store.epoch(s, who)

    def revoke(self, who: str) -> None:
        """A logout: every cookie of `who` stops working, on every replica."""
        if self.factory is not None:
            with self.factory() as s, s.begin():
                auth_store.revoke(s, who)

    def cookie_value(self, token: str, now: float | None = None) -> str:
        """The cookie of a login with `token` (one of `tokens`)."""
        who = principal(token)
        epoch = self.epoch(who)
        expires = int(now if now is not None else time.time()) + SESSION_S
        return f"{who}.{epoch}.{expires}.{self._sign(who, epoch, expires)}"

    def cookie_principal(self, value: str | None, now: float | None = None) -> str | None:
        """Who a valid cookie logged in, else None."""
        parts = (value or "").split(".")
        if len(parts) != 4:
            return None
        who, epoch, exp, sig = parts
        t = now if now is not None else time.time()
        # the server's own maximum age too: a cookie that says it lasts longer than a session (one
        # minted by whoever holds a token, say until 2100) is refused, signed or not
        if who not in self.principals or not epoch.isdigit() or not exp.isdigit():
            return None
        if int(exp) < t or int(exp) > t + SESSION_S + 60:
            return None
        if not _eq(sig, self._sign(who, int(epoch), int(exp))):
            return None
        return who if int(epoch) == self.epoch(who) else None  # a logout since: revoked

    def cookie_ok(self, value: str | None, now: float | None = None) -> bool:
        return self.cookie_principal(value, now) is not None

    def token_ok(self, given: str) -> bool:
        return any(_eq(given, t) for t in self.tokens)

    def require(self, request: Request) -> None:
        """The pages' dependency: a valid bearer token or login cookie, else the login form
        (which says so when no token is configured)."""
        header = request.headers.get("authorization")
        if header is not None:  # a script: no redirects, a plain status
            if not self.enabled:
                raise HTTPException(403, DISABLED)
            if not header.startswith("Bearer "):
                raise HTTPException(401, "expected a bearer token", headers={"WWW-Authenticate": "Bearer"})
            src = throttle_failures(request)
            if not self.token_ok(header[7:]):
                failed(request, src)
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
