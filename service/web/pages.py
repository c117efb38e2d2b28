"""The pages' router: fleet overview, one page per GPU, tiers, the login form, two static files.

Each page reads the dashboard document once, through `document` (the same
`service.dashboard.build` as `GET /v1/dashboard`), and renders `view.py`'s model of it; the fleet
and GPU pages also read the releases known (registered, or with settings of their own), so that a
release filter on one they do not know is a 400, not a page of zeros.
Responses carry a Content-Security-Policy that allows this server only: a page cannot load
anything from another host, even by mistake.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from urllib.parse import parse_qs, urlencode

from fastapi import APIRouter, Depends, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape
from sqlalchemy.orm import Session, sessionmaker

from service import dashboard, store
from service.config import ServiceSettings
from service.ratelimit import failed, throttle_failures
from service.schemas import DashboardOut
from service.tables import ALL_RELEASES
from service.web import view
from service.web.auth import COOKIE, COOKIE_PATHS, PREFIX, SESSION_S, PageAuth, reader_tokens, safe_next
from simulator.workload import DEFAULT_GAME, game_workload

HERE = Path(__file__).parent
STATIC_TYPES = {".css": "text/css; charset=utf-8", ".js": "text/javascript; charset=utf-8"}
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; style-src 'self'; script-src 'self'; img-src 'self' data:; "
                               "form-action 'self'; base-uri 'none'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "Cache-Control": "no-store",  # the studio's data: no shared caches, no back-button leftovers
}


def _f2(x: float | None) -> str:
    return "" if x is None else f"{x:.2f}"


def _int(x: int | None) -> str:
    return "" if x is None else f"{x:,}"


def _g4(x: float | None) -> str:
    """A statistic to four significant digits (effects of 1e-4 and z of 15 on one table)."""
    return "" if x is None else f"{x:.4g}"


def _environment() -> Environment:
    env = Environment(loader=FileSystemLoader(HERE / "templates"), autoescape=select_autoescape(["html"]),
                      undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["f2"] = _f2
    env.filters["int"] = _int
    env.filters["g4"] = _g4
    env.globals["install_days_note"] = view.INSTALL_DAYS_NOTE
    env.globals["docs"] = view.METRIC_DOCS
    env.globals["under_target"] = view.UNDER_TARGET_PCT
    # the fleet's link to the GPUs without reports (the router passes one that keeps the filters)
    env.globals["all_url"] = lambda show: "?reports=all" if show else "?"
    return env


def _static() -> dict[str, tuple[bytes, str, str]]:
    out = {}
    for p in sorted((HERE / "static").iterdir()):
        if p.suffix in STATIC_TYPES:
            raw = p.read_bytes()
            out[p.name] = (raw, STATIC_TYPES[p.suffix], hashlib.sha256(raw).hexdigest()[:16])
    return out


def tier_table(workload: str = DEFAULT_GAME) -> view.TierLadderView:
    from simulator.run import REFERENCE_GPU, nominal_tier_costs
    from simulator.workload import game_workload

    w = game_workload(workload)  # the service's game (FIDELITY_WORKLOAD)
    return view.tier_table([t.name for t in w.tiers], [t.quality for t in w.tiers],
                           nominal_tier_costs(workload),
                           [t.render_scale for t in w.tiers], w.provenance,
                           f"GPU time per frame relative to the top tier, the simulator costing the measured "
                           f"passes on the reference GPU ({REFERENCE_GPU})")


ENV = _environment()
STATIC = _static()


def render(name: str, **ctx: object) -> str:
    """A page's HTML from its template and view model."""
    return ENV.get_template(name).render(static=lambda n: f"{PREFIX}/static/{n}?v={STATIC[n][2]}",
                                         prefix=PREFIX, **{"logged_in": True, **ctx})


def gpu_html(g: view.GpuView, f: view.Filters | None = None) -> str:
    """One GPU's page for the filters it was asked with (window, release)."""
    f = f or view.Filters()
    return render("gpu.html", g=g, f=f, windows=list(view.WINDOWS), back=f"{PREFIX}{f.query()}",
                  title=f"{g.row.name} ({g.row.profile})")


def router(cfg: ServiceSettings, factory: sessionmaker[Session]) -> APIRouter:
    auth = PageAuth(reader_tokens(cfg), factory)
    static = STATIC
    tiers = tier_table(cfg.workload)
    r = APIRouter(prefix=PREFIX, include_in_schema=False)
    viewer = [Depends(auth.require)]

    def document(f: view.Filters, profile: str | None = None) -> DashboardOut:
        # the pages' only read: what GET /v1/dashboard returns for the same window, release and GPU
        with factory() as s:
            release = f.app_version or None
            return dashboard.build(s, dashboard.Query.make(days=f.days, app_version=release, profile=profile),
                                   dashboard.predicted_tiers(game_workload(cfg.workload)))

    def known_releases() -> list[str]:
        """The releases a page can be filtered on: the registered ones and any with settings of its
        own (a release nobody registered counts toward every release: filtered on, it is all zeros)."""
        with factory() as s:
            own = {rel for _, rel in store.all_rows(s)}
            return sorted(({r.app_version for r in store.releases(s)} | own) - {ALL_RELEASES, ""})

    def unknown_release(f: view.Filters, known: list[str]) -> HTMLResponse | None:
        if not f.app_version or f.app_version in known:
            return None
        if not known:
            return bad_request("app_version: the dashboard has no app versions yet")
        return bad_request(f"app_version must be one of {', '.join(known)}, not {f.app_version!r}")

    def page(name: str, status: int = 200, **ctx: object) -> HTMLResponse:
        return HTMLResponse(render(name, **ctx), status_code=status, headers=SECURITY_HEADERS)

    def bad_request(msg: str) -> HTMLResponse:
        return page("error.html", 400, title="Bad request", message=msg)

    @r.get("", response_class=HTMLResponse, dependencies=viewer)
    def fleet(request: Request) -> HTMLResponse:
        try:
            f = view.Filters.from_query(request.query_params)
        except ValueError as exc:
            return bad_request(str(exc))
        known = known_releases()
        if (refused := unknown_release(f, known)) is not None:
            return refused
        v = view.fleet(document(f), tiers, f, known, drain_limit=cfg.policy_max_drain_pct_per_h)

        def kept(reports: str = f.reports) -> dict[str, str]:
            return {k: val for k, val in (("window", f.window), ("vendor", f.vendor), ("tier", f.tier),
                                          ("app_version", f.app_version), ("reports", reports)) if val}

        def sort_url(key: str) -> str:
            desc = f.sort == key and not f.desc
            return f"{PREFIX}?" + urlencode({**kept(), "sort": key, "dir": "desc" if desc else "asc"})

        def all_url(show: bool) -> str:
            """The same page with the GPUs without reports shown (or hidden again)."""
            q = {**kept("all" if show else ""), "sort": f.sort, "dir": "desc" if f.desc else "asc"}
            return f"{PREFIX}?" + urlencode(q)

        return page("fleet.html", v=v, columns=view.FLEET_COLUMNS, windows=list(view.WINDOWS),
                    sort_url=sort_url, all_url=all_url, title="Fleet overview",
                    missing_p90=all(x.frame_p90_ms is None for x in v.rows),
                    missing_trend=all(x.trend is None for x in v.rows))

    @r.get("/gpus/{profile}", response_class=HTMLResponse, dependencies=viewer)
    def gpu_page(profile: str, request: Request) -> HTMLResponse:
        if len(profile) > 64:
            return bad_request("profile id is at most 64 characters")
        try:
            f = view.Filters.from_query(request.query_params)
        except ValueError as exc:
            return bad_request(str(exc))
        if (refused := unknown_release(f, known_releases())) is not None:
            return refused
        g = view.gpu(document(f, profile), profile)
        # the document of one GPU always has its entry: one with no settings, history or reports is unknown
        if g is None or (g.row.tier is None and not g.row.sessions and not g.changes):
            return page("error.html", 404, title="Unknown GPU",
                        message=f"no GPU {profile!r} in the dashboard (no settings and no reports)")
        return HTMLResponse(gpu_html(g, f), headers=SECURITY_HEADERS)

    @r.get("/tiers", response_class=HTMLResponse, dependencies=viewer)
    def tiers_page() -> HTMLResponse:
        return page("tiers.html", t=view.tiers_view(document(view.Filters()), tiers), title="Tiers")

    @r.get("/login", response_class=HTMLResponse)
    def login_form(next: str | None = None) -> HTMLResponse:
        return page("login.html", 200 if auth.enabled else 403, title="Log in", next=safe_next(next),
                    error=None, enabled=auth.enabled, logged_in=False)

    @r.post("/login", response_class=HTMLResponse)
    async def login(request: Request) -> Response:
        ctype = request.headers.get("content-type", "").split(";")[0].strip()
        if ctype != "application/x-www-form-urlencoded":
            return page("error.html", 415, title="Unsupported form",
                        message="post the login form (application/x-www-form-urlencoded)", logged_in=False)
        form = parse_qs((await request.body()).decode("utf-8", "replace"))
        token = (form.get("token") or [""])[0]
        target = safe_next((form.get("next") or [None])[0])
        src = throttle_failures(request)  # 429 while this address's failures are used up
        if not auth.token_ok(token):
            failed(request, src)
            return page("login.html", 403 if not auth.enabled else 401, title="Log in", next=target,
                        error="That token is not the dashboard token." if auth.enabled else None,
                        enabled=auth.enabled, logged_in=False)
        resp = RedirectResponse(target, status_code=303, headers=SECURITY_HEADERS)
        value = auth.cookie_value(token)
        for path in COOKIE_PATHS:  # the pages, and the JSON their nav links to
            resp.set_cookie(COOKIE, value, max_age=SESSION_S, path=path, httponly=True,
                            samesite="strict", secure=request.url.scheme == "https")
        return resp

    @r.post("/logout")
    def logout(request: Request) -> Response:
        # revoked server-side: a copy of the cookie (another browser, a stolen one) stops working too
        if who := auth.cookie_principal(request.cookies.get(COOKIE)):
            auth.revoke(who)
        resp = RedirectResponse(f"{PREFIX}/login", status_code=303, headers=SECURITY_HEADERS)
        for path in COOKIE_PATHS:
            resp.delete_cookie(COOKIE, path=path, httponly=True, samesite="strict")
        return resp

    @r.get("/static/{name}")
    def static_file(name: str, request: Request) -> Response:
        if name not in static:
            return Response("not found", status_code=404, media_type="text/plain")
        raw, ctype, tag = static[name]
        headers = {"ETag": f'"{tag}"', "Cache-Control": "public, max-age=86400",
                   "X-Content-Type-Options": "nosniff"}
        if request.headers.get("if-none-match") == f'"{tag}"':
            return Response(status_code=304, headers=headers)
        return Response(raw, media_type=ctype, headers=headers)

    return r
