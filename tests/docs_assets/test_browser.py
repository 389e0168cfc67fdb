"""``/docs`` and ``/redoc`` in a real browser with every other host cut off: Debian's Chromium
driven by Playwright against a real ``hailfleet serve`` process, as the dashboard's browser
tests (``tests/dashboard/test_browser.py``) run.

Every request to another host is aborted *and* recorded; none may be made.  Skipped only when
``/usr/bin/chromium`` (or Playwright) is missing outside CI (``CI`` set: it fails instead).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest

from tests.e2e.server import Server

ADMIN = "docs-test-admin"
WAIT_MS = 15_000

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("docs-server")
    with Server(f"sqlite:///{tmp / 'hailfleet.db'}", ADMIN, log_dir=tmp) as srv:
        yield srv


@dataclass
class Offline:
    """A page whose requests to any host but the service's are aborted and recorded."""

    page: Any
    other_hosts: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


@pytest.fixture
def offline(browser: Any, server: Server) -> Iterator[Offline]:
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    here = urlsplit(server.url).netloc
    page = context.new_page()
    page.set_default_timeout(WAIT_MS)
    seen = Offline(page)

    def route(route: Any) -> None:
        url = route.request.url
        if urlsplit(url).scheme in ("http", "https", "ws", "wss") and urlsplit(url).netloc != here:
            seen.other_hosts.append(url)
            route.abort()
        else:
            route.continue_()

    context.route("**/*", route)
    page.on("console", lambda m: seen.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda exc: seen.errors.append(f"uncaught: {exc}"))
    try:
        yield seen
    finally:
        context.close()


def _summaries(server: Server) -> list[str]:
    spec = httpx.get(server.url + "/openapi.json").json()
    return [op["summary"] for item in spec["paths"].values() for op in item.values()]


def test_swagger_ui_renders_every_operation_offline(offline: Offline, server: Server) -> None:
    p = offline.page
    p.goto(server.url + "/docs")
    p.wait_for_selector(".opblock")
    summaries = _summaries(server)
    shown = p.locator(".opblock-summary-description").all_text_contents()
    assert sorted(s.strip() for s in shown) == sorted(summaries)
    assert p.locator(".opblock").count() == len(summaries)
    # The document's security scheme: "Authorize" takes a bearer token.
    assert p.locator("button.authorize").count() == 1
    # Try it out: GET /healthz from the page, to this service.
    block = p.locator(".opblock-get", has_text="/healthz")
    block.locator(".opblock-summary").click()
    block.locator("button.try-out__btn").click()
    block.locator("button.execute").click()
    status = block.locator(".live-responses-table tbody td.response-col_status")
    status.wait_for()
    assert status.inner_text().strip() == "200"
    assert '"status": "ok"' in block.locator(".live-responses-table .highlight-code").inner_text()
    assert offline.other_hosts == []
    assert offline.errors == []


def test_redoc_renders_every_operation_offline(offline: Offline, server: Server) -> None:
    p = offline.page
    p.goto(server.url + "/redoc")
    summaries = _summaries(server)
    p.wait_for_selector(f"h2:has-text({summaries[-1]!r})", state="attached")
    headings = {h.strip() for h in p.locator("h2").all_text_contents()}
    assert set(summaries) <= headings
    assert offline.other_hosts == []
    # Redocly's logo (from their CDN) is refused by the page's policy before any request.
    assert all("cdn.redoc.ly" in e and "Content Security Policy" in e for e in offline.errors), (
        offline.errors
    )
