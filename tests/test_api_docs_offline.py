"""`/docs` (Swagger UI) and `/redoc` in a real headless Chromium against a real `fidelity serve`,
with every request to a host other than the server's own aborted: the pages must still list the
API's operations, because their assets are the server's own (`service.api_docs.mount_offline_docs`),
and they must not even try another host."""

from __future__ import annotations

from collections.abc import Iterator
from urllib.parse import urlparse

import pytest
from playwright.sync_api import sync_playwright

from service.web.browser import launch

from .servers import HTTP, Server

pytestmark = pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)

# operations a game client and an operator need, as Swagger UI and ReDoc title them
OPERATIONS = ("/v1/settings", "/v1/analytics/sessions", "/v1/dashboard")


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with sync_playwright() as pw:
        b = launch(pw)
        try:
            yield b
        finally:
            b.close()


def _offline_page(browser: object, server: Server) -> tuple[object, list[str]]:
    own = urlparse(server.url).netloc
    blocked: list[str] = []
    page = browser.new_page()  # type: ignore[attr-defined]

    def only_local(route: object) -> None:
        url = route.request.url  # type: ignore[attr-defined]
        if urlparse(url).scheme in ("data", "blob") or urlparse(url).netloc == own:
            route.continue_()  # type: ignore[attr-defined]
        else:
            blocked.append(url)
            route.abort()  # type: ignore[attr-defined]

    page.route("**/*", only_local)
    return page, blocked


def test_swagger_ui_lists_the_operations_with_external_requests_blocked(server: Server,
                                                                       browser: object) -> None:
    page, blocked = _offline_page(browser, server)
    page.goto(f"{server.url}/docs")  # type: ignore[attr-defined]
    page.wait_for_selector(".opblock", timeout=30_000)  # type: ignore[attr-defined]
    paths = page.locator(".opblock-summary-path").all_inner_texts()  # type: ignore[attr-defined]
    listed = {p.replace("\u200b", "").strip() for p in paths}
    for op in OPERATIONS:
        assert op in listed, sorted(listed)
    assert len(listed) >= 10
    assert blocked == []
    page.close()  # type: ignore[attr-defined]


def test_redoc_lists_the_operations_with_external_requests_blocked(server: Server, browser: object) -> None:
    page, blocked = _offline_page(browser, server)
    page.goto(f"{server.url}/redoc")  # type: ignore[attr-defined]
    page.wait_for_selector("[data-section-id^='operation/']", timeout=60_000)  # type: ignore[attr-defined]
    n = page.locator("[data-section-id^='operation/']").count()  # type: ignore[attr-defined]
    assert n >= 10
    text = page.inner_text("body")  # type: ignore[attr-defined]
    assert all(op in text for op in OPERATIONS)
    assert blocked == []
    page.close()  # type: ignore[attr-defined]


def test_the_docs_assets_are_served_by_the_service(server: Server) -> None:
    html = HTTP.get(f"{server.url}/docs").text
    assert "cdn." not in html and "/docs-assets/swagger-ui-bundle.js" in html
    js = HTTP.get(f"{server.url}/docs-assets/swagger-ui-bundle.js")
    assert js.status_code == 200 and len(js.content) > 100_000
    assert "/redoc/redoc.standalone.js" in HTTP.get(f"{server.url}/redoc").text
    redoc = HTTP.get(f"{server.url}/redoc/redoc.standalone.js")
    assert redoc.status_code == 200 and b"cdn.redoc.ly" not in redoc.content and len(redoc.content) > 100_000
