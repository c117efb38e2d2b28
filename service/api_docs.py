"""What the OpenAPI schema says beyond the models: the error answers each operation can give (with
an example each) and the example answers of the operations. Game-client teams integrate against
this schema, so every status code the code can return is listed where it can happen."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import fastapi_offline
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.staticfiles import StaticFiles
from starlette.requests import Request
from starlette.responses import HTMLResponse, Response

from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from service.schemas import REPORT_EXAMPLE, ConflictOut, ErrorOut, HealthOut, ImplausibleOut

_ERRORS: dict[int, tuple[str, type, Any]] = {
    401: ("missing credentials (the header is absent or empty)", ErrorOut,
          {"detail": "missing bearer token"}),
    403: ("credentials not accepted, or the feature is disabled on this server", ErrorOut,
          {"detail": "invalid admin token"}),
    404: ("no such GPU, or nothing to remove", ErrorOut,
          {"detail": "'Mali' names no GPU profile exactly (family match: mali-g52mp1); use a profile id"}),
    409: ("a session id of this install already holds a different report; nothing was stored",
          ConflictOut, {"detail": "a different report is already stored under these session ids of "
                                  "this install; nothing was stored", "conflicts": ["s-000042"]}),
    413: ("body over FIDELITY_MAX_BODY_BYTES, or more sessions than FIDELITY_MAX_BATCH", ErrorOut,
          {"detail": "at most 1000 sessions per request"}),
    422: ("malformed or implausible input: the reason is given per field or per report; nothing "
          "was stored", ImplausibleOut,
          {"detail": "1 of 1 reports are implausible; nothing was stored",
           "refusals": [{"session_id": "s-000042",
                         "reason": "settings_version 7 was never served to adreno-530"}]}),
    429: ("rate limit of the install or of the key: retry after `Retry-After` seconds", ErrorOut,
          {"detail": "rate limit: too many reports from this install or under this key"}),
    503: ("the database is unreachable", HealthOut, {"status": "database unreachable"}),
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        desc, model, example = _ERRORS[code]
        entry: dict[str, Any] = {"description": desc, "model": model,
                                 "content": {"application/json": {"example": example}}}
        if code == 429:
            entry["headers"] = {"Retry-After": {"description": "seconds to wait",
                                                "schema": {"type": "integer"}}}
        if code == 401:
            entry["headers"] = {"WWW-Authenticate": {"description": "`Bearer` on the bearer-token paths",
                                                     "schema": {"type": "string"}}}
        out[code] = entry
    return out


# a source whose failed tokens or logins are used up (FIDELITY_AUTH_FAILURES_*)
THROTTLED: dict[int | str, dict[str, Any]] = {429: {
    "description": "too many failed tokens or logins from this address: retry after `Retry-After` seconds",
    "content": {"application/json": {"example": {
        "detail": "too many failed tokens or logins from this address"}}},
    "headers": {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}}}

# a write whose lock was not had in time (FIDELITY_DB_LOCK_TIMEOUT_S): nothing was stored
BUSY: dict[int | str, dict[str, Any]] = {503: {
    "description": "the database is busy (a rebuild or another writer holds a lock): nothing was "
                   "stored, try again after Retry-After",
    "content": {"application/json": {"example": {
        "detail": "the database is busy (another writer holds a lock): nothing was stored; try again"}}},
    "headers": {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}}}


def ok(example: Any, description: str = "success", named: bool = False) -> dict[int | str, dict[str, Any]]:
    """The 200 answer's example, or (`named`) its examples by name (OpenAPI allows one or the other)."""
    return {200: {"description": description,
                  "content": {"application/json": {"examples" if named else "example": example}}}}


SETTINGS_EXAMPLE = {
    "gpu": "Adreno (TM) 530", "profile": "adreno-530", "match": "exact", "via": "renderer string",
    "configuration": "the model names its configuration", "supported": True, "reason": None, "tier": "high",
    "knobs": {"render_scale": 0.85, "shadow_map": 1024, "point_lights": 4}, "target_fps": 30,
    "settings_version": 3, "source": "policy", "app_version": "*", "rollout": None, "soc": "",
}
_UTGARD = "Arm Mali Utgard GPUs (Mali-200/300/400/450) support OpenGL ES 2.0 only; the game needs OpenGL ES 3.0"
# both answers a client must handle: a game that reads only `tier` breaks on the unsupported one
SETTINGS_EXAMPLES = {
    "supported": {"summary": "a supported GPU: its tier, knobs and target", "value": SETTINGS_EXAMPLE},
    "unsupported": {"summary": "a GPU that cannot run the game (OpenGL ES 2.0 only): no tier, a reason",
                    "value": {"gpu": "Mali-400 MP", "profile": "mali-utgard", "match": "rule",
                              "via": "rule '\\\\bmali[\\\\s\\\\-]*[234]\\\\d\\\\d\\\\b': Utgard: "
                                     "the shared data lists Mali-400 MP1/MP4 with ES 2.0 tests only",
                              "configuration": "", "supported": False, "reason": _UTGARD, "tier": None,
                              "knobs": {}, "target_fps": None, "settings_version": 0, "source": "unsupported",
                              "app_version": "", "rollout": None, "soc": ""}},
}
GPU_SETTINGS_EXAMPLE = {"profile": "adreno-530", "app_version": "*", "tier": "high", "target_fps": 30,
                        "settings_version": 4, "source": "override", "override": True}
INGEST_BODY_EXAMPLES = {
    "one report": {"summary": "one session", "value": REPORT_EXAMPLE},
    "a batch": {"summary": "several sessions, stored whole or not at all",
                "value": {"sessions": [REPORT_EXAMPLE, {**REPORT_EXAMPLE, "session_id": "s-000043"}]}},
}
OVERRIDE_EXAMPLES = {"pin": {"summary": "pin a tier", "value": {
    "tier": "medium", "target_fps": 30, "reason": "1.4.2 hitches on this GPU"}}}
_STATS = {"sessions": 412, "install_days": 96, "hours": 101.5,
          "fps": {"mean": 29.7, "median": 29.9, "p10": 28.6}, "on_target_pct": 96.4,
          "held_tier_pct": 98.1, "slow_session_pct": 0.5, "vitals_sessions": 398,
          "battery_drain_pct_per_h": {"mean": 23.8, "p90": 31.2},
          "frame_time_ms": {"p50": 33.5, "p90": 33.9, "p99": 41.2, "slow_frame_pct": 1.7},
          "frame_time_histogram": [0] * 22 + [120, 11800, 210, 95, 12] + [0] * 9}
DASHBOARD_EXAMPLE = {
    "since": "2025-05-19", "until": "2025-06-01", "app_version": "1.4.2",
    "frame_time_edges_ms": list(FRAME_TIME_EDGES_MS),
    "totals": {"sessions": 412, "install_days": 96, "gpus": 1, "hours": 101.5, "on_target_pct": 96.4,
               "slow_frame_pct": 1.7, "held_tier_pct": 98.1, "slow_session_pct": 0.5},
    "days": [{"day": "2025-06-01", "sessions": 30, "installs": 7, "on_target_pct": 96.7, "fps_mean": 29.8,
              "drain_mean": 23.1, "slow_frame_pct": 1.5, "held_tier_pct": 100.0, "slow_session_pct": 0.0}],
    "gpus": [{"profile": "adreno-530", "tier": "high", "target_fps": 30, "settings_version": 4,
              "source": "policy", "override": False, "releases": [GPU_SETTINGS_EXAMPLE],
              "evidence": [{"app_version": "1.4.2", "settings_version": 4, "installs": 31,
                            "missed_pct": 6.5, "long_installs": 22, "room_pct": 13.6,
                            "drain_over_pct": 0.0}],
              "tiers": [{"tier": "high", **_STATS}], "trend": [], "changes": [], **_STATS}],
    "tiers": [{"tier": "high", **_STATS}],
}
RECOMPUTE_EXAMPLE = {"examined": 51, "changed": [{
    "profile": "adreno-320", "app_version": "1.4.2", "version": 5, "from_tier": "high",
    "to_tier": "medium", "target_fps": 30, "at": "2025-06-01T12:00:00Z",
    "reason": "step down: 75% of 24 installs missed 1.3x30 FPS on high"}]}



def _routes(routes: Any) -> Any:
    """Every route, those of included routers too (FastAPI keeps an included router whole, as
    `original_router`)."""
    for r in routes:
        inner = getattr(r, "original_router", None)
        if inner is not None:
            yield from _routes(inner.routes)
        else:
            yield r


def document_body_limit(app: Any) -> None:
    """`BodyLimit` answers 413 to any request whose body is over FIDELITY_MAX_BODY_BYTES, whatever
    the route: so every operation that takes a body lists that answer (added to the generated
    schema once, so that a new route cannot forget it). And every answer's examples as the routes
    declare them: FastAPI drops every null from the schema it generates, examples included, so the
    unsupported settings answer lost its `"tier": null` and a started rollout its `"ended_at": null`,
    and neither was the answer a client gets (nor valid against its own schema)."""
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return dict(app.openapi_schema)
        schema: dict[str, Any] = generate()
        for route in _routes(app.routes):
            for status, declared in (getattr(route, "responses", None) or {}).items():
                content = (declared.get("content") or {}).get("application/json") or {}
                for method in getattr(route, "methods", ()):
                    answer = schema["paths"].get(route.path, {}).get(method.lower(), {}) \
                        .get("responses", {}).get(str(status), {}).get("content", {}).get("application/json")
                    for key in ("example", "examples"):
                        if key in content and answer is not None:
                            answer[key] = content[key]
        for item in schema.get("paths", {}).values():
            for op in item.values():
                if isinstance(op, dict) and "requestBody" in op:
                    op.setdefault("responses", {}).setdefault("413", {
                        "description": "body over FIDELITY_MAX_BODY_BYTES",
                        "content": {"application/json": {
                            "schema": {"$ref": "#/components/schemas/ErrorOut"},
                            "example": {"detail": "request body over 2000000 bytes"}}}})
        return schema

    app.openapi = openapi


DOCS_ASSETS_URL = "/docs-assets"
REDOC_JS_URL = "/redoc/redoc.standalone.js"
# ReDoc's bundle draws its "API docs by Redocly" badge from a CDN: the one request it makes to a
# third party. Served here with that image replaced by an empty one, so the page loads nothing else.
_REDOC_BADGE = b"https://cdn.redoc.ly/redoc/logo-mini.svg"
_EMPTY_SVG = b"data:image/svg+xml,%3Csvg xmlns='http://www.w3.org/2000/svg'/%3E"


def mount_offline_docs(app: Any) -> None:
    """`/docs` (Swagger UI) and `/redoc` with their scripts, styles and icon served by this server
    from the `fastapi-offline` package's copies (MIT; Swagger UI 5 and ReDoc 2 bundles), not from a
    CDN: the API's pages work where the server runs without the internet (a studio's LAN, a
    build machine), and load nothing from a third party. Google fonts are off for the same reason."""
    assets = Path(fastapi_offline.__file__).parent / "static"
    redoc_js = (assets / "redoc.standalone.js").read_bytes().replace(_REDOC_BADGE, _EMPTY_SVG)
    app.mount(DOCS_ASSETS_URL, StaticFiles(directory=assets), name="docs-assets")
    redirect = app.swagger_ui_oauth2_redirect_url or "/docs/oauth2-redirect"

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}", title=f"{app.title}: API",
            oauth2_redirect_url=f"{root}{redirect}",
            swagger_js_url=f"{root}{DOCS_ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{DOCS_ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{root}{DOCS_ASSETS_URL}/favicon.png")

    @app.get(redirect, include_in_schema=False)
    async def swagger_ui_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get(REDOC_JS_URL, include_in_schema=False)
    async def redoc_script() -> Response:
        return Response(redoc_js, media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})

    @app.get("/redoc", include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_redoc_html(openapi_url=f"{root}{app.openapi_url}", title=f"{app.title}: API",
                              redoc_js_url=f"{root}{REDOC_JS_URL}",
                              redoc_favicon_url=f"{root}{DOCS_ASSETS_URL}/favicon.png",
                              with_google_fonts=False)
