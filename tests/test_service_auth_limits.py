"""Credentials an attacker cannot grind and cookies it cannot stretch, in the real server: failed
tokens and logins throttled per source address (429 with Retry-After, even for the right token,
until the source may try again), a login cookie that claims to outlive a session refused, a logout
that revokes (every copy of the cookie, server-side), and no Host header reflected in a redirect."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from service.web.auth import COOKIE, SESSION_S, PageAuth

from .servers import ADMIN_TOKEN, DASHBOARD_TOKEN, HTTP, Server, base_env, seed_database

BURST = 5


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    url = f"sqlite:///{tmp_path_factory.mktemp('auth') / 'service.sqlite3'}"
    seed_database(url)
    s = Server(url, base_env(FIDELITY_AUTH_FAILURES_PER_MIN="0.5", FIDELITY_AUTH_FAILURES_BURST=str(BURST),
                             FIDELITY_TRUSTED_PROXIES="127.0.0.1"))
    s.start()
    try:
        yield s
    finally:
        s.stop()


def test_failed_tokens_are_throttled_per_source(srv: Server) -> None:
    me = {"X-Forwarded-For": "203.0.113.50"}
    wrong = {**me, "Authorization": "Bearer guess"}
    codes = [HTTP.get(f"{srv.url}/v1/admin/gpus", headers=wrong).status_code for _ in range(BURST + 3)]
    assert codes == [403] * BURST + [429] * 3, codes
    right = {**me, "Authorization": f"Bearer {ADMIN_TOKEN}"}
    r = HTTP.get(f"{srv.url}/v1/admin/gpus", headers=right)
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1  # no more guesses, right or wrong
    # the dashboard's token and the login form share the address's allowance
    assert HTTP.get(f"{srv.url}/v1/dashboard", headers={**me, "Authorization": "Bearer x"}).status_code == 429
    form = HTTP.post(f"{srv.url}/dashboard/login", data={"token": "guess"}, headers=me)
    assert form.status_code == 429
    # another address is not held back by this one's failures
    other = {"X-Forwarded-For": "203.0.113.51", "Authorization": f"Bearer {ADMIN_TOKEN}"}
    assert HTTP.get(f"{srv.url}/v1/admin/gpus", headers=other).status_code == 200


def test_a_cookie_that_claims_to_outlive_a_session_is_refused(srv: Server) -> None:
    auth = PageAuth((DASHBOARD_TOKEN, ADMIN_TOKEN))  # the server's epochs are 0 until a logout
    good = auth.cookie_value(DASHBOARD_TOKEN)
    far = auth.cookie_value(DASHBOARD_TOKEN, now=4102444800 - SESSION_S)  # signed, expiring in 2100
    page = f"{srv.url}/dashboard"
    assert httpx.get(page, cookies={COOKIE: good}).status_code == 200
    r = httpx.get(page, cookies={COOKIE: far})
    assert r.status_code == 303 and r.headers["location"].startswith("/dashboard/login")


def test_redirects_never_repeat_the_host_header(srv: Server) -> None:
    r = HTTP.get(f"{srv.url}/v1/settings/", params={"gpu": "adreno-530"}, headers={"Host": "evil.example"})
    assert r.status_code == 307, r.text
    assert r.headers["location"].startswith("/v1/settings") and "evil" not in r.headers["location"]


def test_a_logout_revokes_every_copy_of_the_cookie(srv: Server) -> None:
    """A cookie copied before the logout (another browser, a stolen one) stops opening the pages
    and the JSON; a login after it works; the admin token's logins are another principal's."""
    me = {"X-Forwarded-For": "203.0.113.60"}

    def login(token: str) -> str:
        r = HTTP.post(f"{srv.url}/dashboard/login", data={"token": token, "next": "/dashboard"}, headers=me)
        assert r.status_code == 303, r.text
        return r.cookies.get(COOKIE, path="/dashboard")  # set for the pages' path and the JSON's

    copy, admin = login(DASHBOARD_TOKEN), login(ADMIN_TOKEN)
    page, data = f"{srv.url}/dashboard", f"{srv.url}/v1/dashboard"
    assert httpx.get(page, cookies={COOKIE: copy}).status_code == 200
    assert httpx.get(data, cookies={COOKIE: copy}).status_code == 200
    r = httpx.post(f"{srv.url}/dashboard/logout", cookies={COOKIE: copy})
    assert r.status_code == 303 and COOKIE in r.headers.get("set-cookie", "")
    assert httpx.get(page, cookies={COOKIE: copy}).status_code == 303  # to the login form
    assert httpx.get(data, cookies={COOKIE: copy}).status_code in (401, 403)
    assert httpx.get(page, cookies={COOKIE: admin}).status_code == 200  # another principal
    again = login(DASHBOARD_TOKEN)
    assert httpx.get(page, cookies={COOKIE: again}).status_code == 200
