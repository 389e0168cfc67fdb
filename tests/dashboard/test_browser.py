"""The dashboard in a real browser: Debian's Chromium driven by Playwright, against a real
``hailfleet serve`` process on a free loopback port with its own SQLite database.

Skipped only when ``/usr/bin/chromium`` (or Playwright) is missing outside CI; ``.ci/run`` and
the Makefile install Chromium, so in CI (``CI`` set) a missing browser fails instead.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.engine import random_city_network
from app.settings import DEFAULT_PLANNER
from tests.e2e.server import Server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ADMIN = "dashboard-test-admin"
VIEWER = "dashboard-test-viewer"
VIEW = {"Authorization": f"Bearer {VIEWER}"}
_ENV = {"HAILFLEET_VIEWER_TOKEN": VIEWER}
WAIT_MS = 15_000
"""Bound on every wait for the page (except where the issue sets one)."""

pytestmark = pytest.mark.timeout(120)


def _unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason}, but CI must run the browser tests (.ci/run installs chromium)")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium (Debian's), shared by the module's tests."""
    if not os.access(CHROMIUM, os.X_OK):
        _unavailable(f"{CHROMIUM} is not installed (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed (pip install -e '.[dev]')")
    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One service (the default paper-campus network) for the module's tests."""
    tmp = tmp_path_factory.mktemp("dashboard-server")
    with Server(f"sqlite:///{tmp / 'hailfleet.db'}", ADMIN, env=_ENV, log_dir=tmp) as srv:
        yield srv


class Page:
    """A browser page on the dashboard that records console errors and uncaught exceptions."""

    def __init__(self, browser: Any, url: str) -> None:
        self.errors: list[str] = []
        self.context = browser.new_context(viewport={"width": 1400, "height": 900})
        self.page = self.context.new_page()
        self.page.set_default_timeout(WAIT_MS)
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda exc: self.errors.append(f"uncaught: {exc}"))
        self.url = url

    def open(self) -> Any:
        """Load the dashboard from ``/`` with the viewer token and wait for its first update."""
        self.page.goto(f"{self.url}/#token={VIEWER}")
        self.page.wait_for_selector("#map[data-updates]", state="attached")
        return self.page

    def close(self) -> None:
        self.context.close()


@pytest.fixture
def page(browser: Any, server: Server) -> Iterator[Page]:
    p = Page(browser, server.url)
    try:
        yield p
    finally:
        p.close()


def _register(server: Server, name: str) -> tuple[str, dict[str, str]]:
    r = httpx.post(server.url + "/v1/vehicles", json={"name": name}, headers=server.admin)
    assert r.status_code == 201, r.text
    return r.json()["id"], {"Authorization": f"Bearer {r.json()['token']}"}


def _post(server: Server, vid: str, auth: dict[str, str], body: dict[str, Any]) -> None:
    r = httpx.post(f"{server.url}/v1/vehicles/{vid}/observations", json=body, headers=auth)
    assert r.status_code == 200, r.text


def _observe(
    server: Server, name: str, link: str, *, pedestrians: int, window_s: float, event_time: float
) -> None:
    """Register vehicle `name` and post one batch counting `pedestrians` on `link`."""
    vid, auth = _register(server, name)
    count = {"link": link, "pedestrians": pedestrians, "window_s": window_s, "time": event_time}
    _post(server, vid, auth, {"seq": 1, "event_time": event_time, "link_counts": [count]})


def _network(server: Server) -> dict[str, Any]:
    body: dict[str, Any] = httpx.get(server.url + "/v1/network", headers=VIEW).json()
    return body


def _link_state(page: Any, link: str) -> tuple[str, int]:
    el = page.locator(f'#links line[data-link="{link}"]')
    return el.get_attribute("stroke"), int(el.get_attribute("data-level"))


def _wait_for_new_stroke(page: Any, link: str, before: str, timeout: float = WAIT_MS) -> None:
    """Wait until `link` is drawn in another colour than `before` (within `timeout` ms)."""
    page.wait_for_function(
        "([id, before]) => document.querySelector(`#links line[data-link='${id}']`)"
        ".getAttribute('stroke') !== before",
        arg=[link, before],
        timeout=timeout,
    )


def test_the_page_loads_cleanly_and_draws_every_node_and_link(
    page: Page, server: Server, tmp_path: Path
) -> None:
    p = page.open()
    net = _network(server)
    assert p.get_attribute("#map", "data-nodes-drawn") == str(len(net["nodes"]))
    assert p.get_attribute("#map", "data-links-drawn") == str(len(net["links"]))
    drawn_links = p.eval_on_selector_all("#links line", "els => els.map(e => e.dataset.link)")
    drawn_nodes = p.eval_on_selector_all("#nodes circle", "els => els.map(e => e.dataset.node)")
    assert sorted(drawn_links) == sorted(link["id"] for link in net["links"])
    assert sorted(drawn_nodes) == sorted(node["id"] for node in net["nodes"])
    p.wait_for_selector("#status[data-state='live']")
    assert p.text_content("#plan") and DEFAULT_PLANNER in p.text_content("#plan")
    # The forgetting in force, as the plan says it.
    half_life = httpx.get(f"{server.url}/v1/plan", headers=VIEW).json()["half_life_s"]
    want = "off (never forgets)" if half_life is None else "half-life "
    assert want in (p.text_content("#plan") or "")
    assert p.locator("#node-table tbody tr").count() == len(net["nodes"])
    shot = tmp_path / "dashboard.png"
    p.screenshot(path=str(shot))
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert page.errors == []


def test_a_posted_observation_changes_the_drawn_uncertainty_within_2_s(
    page: Page, server: Server
) -> None:
    p = page.open()
    p.wait_for_selector("#status[data-state='live']")
    link = _network(server)["links"][7]["id"]
    stroke, level = _link_state(p, link)
    _observe(server, "observer", link, pedestrians=3, window_s=600.0, event_time=30.0)
    posterior = next(
        x
        for x in httpx.get(server.url + "/v1/posteriors/links", headers=VIEW).json()
        if x["link"] == link
    )
    assert posterior["observed_s"] == 600.0
    _wait_for_new_stroke(p, link, stroke, timeout=2000)
    new_stroke, new_level = _link_state(p, link)
    assert new_stroke != stroke and new_level < level
    assert page.errors == []


def test_clicking_a_node_opens_its_forecast_pmf(page: Page, server: Server) -> None:
    p = page.open()
    node = _network(server)["nodes"][5]["id"]
    assert p.is_hidden("#forecast-panel")
    p.click(f'#nodes circle[data-node="{node}"]')
    p.wait_for_selector("#forecast-chart[data-bars]")
    assert p.is_visible("#forecast-panel")
    assert p.text_content("#forecast-node") == node
    pmf = httpx.get(
        f"{server.url}/v1/nodes/{node}/forecast", params={"max_count": 20}, headers=VIEW
    ).json()["pmf"]
    heights = p.eval_on_selector_all(
        "#forecast-chart rect.chart-bar", "els => els.map(e => +e.getAttribute('height'))"
    )
    assert len(heights) == len(pmf)
    assert int(np.argmax(heights)) == int(np.argmax(pmf))
    assert np.allclose(np.array(heights) / max(heights), np.array(pmf) / max(pmf), atol=1e-3)
    assert "selected" in (p.get_attribute(f'#nodes circle[data-node="{node}"]', "class") or "")
    # How old the node's evidence is, as the forecast says it.
    age = httpx.get(f"{server.url}/v1/nodes/{node}/forecast", headers=VIEW).json()["evidence_age_s"]
    evidence = p.text_content("#forecast-evidence") or ""
    assert ("no evidence yet" in evidence) == (age is None), evidence
    assert age is None or "newest evidence" in evidence
    assert page.errors == []


def test_vehicles_are_drawn_with_their_orders(page: Page, server: Server) -> None:
    net = _network(server)
    vehicles = [_register(server, f"shuttle-{i}") for i in range(3)]
    for i, (vid, auth) in enumerate(vehicles):
        node = net["nodes"][3 * i]["id"]
        _post(
            server,
            vid,
            auth,
            {
                "seq": 1,
                "event_time": 60.0 + i,
                "status": {"node": node, "state": "free", "time": 60.0 + i},
            },
        )
    orders = {
        vid: httpx.get(f"{server.url}/v1/vehicles/{vid}/assignment", headers=auth).json()
        for vid, auth in vehicles
    }
    p = page.open()
    for vid, order in orders.items():
        p.wait_for_selector(f'#vehicles [data-vehicle="{vid}"]', state="attached")
        if order["kind"] == "wait":
            p.wait_for_selector(f'#routes circle.ring[data-vehicle="{vid}"]', state="attached")
        elif order["kind"] == "route":
            p.wait_for_selector(f'#routes polyline[data-vehicle="{vid}"]', state="attached")
    for vid, order in orders.items():
        mark = p.locator(f'#vehicles [data-vehicle="{vid}"]')
        assert mark.get_attribute("data-kind") == order["kind"]
    assert p.locator("#fleet li").count() >= len(vehicles)
    assert page.errors == []


def test_the_node_table_sorts_by_a_clicked_column(page: Page, server: Server) -> None:
    p = page.open()
    p.click("#node-table th[data-key='node']")
    ids = p.eval_on_selector_all("#node-table tbody tr", "els => els.map(e => e.dataset.node)")
    assert ids == sorted(ids, key=lambda s: (len(s), s))
    p.click("#node-table th[data-key='expected_customers']")
    ids = p.eval_on_selector_all("#node-table tbody tr", "els => els.map(e => e.dataset.node)")
    expected = {
        n["node"]: n["expected_customers"]
        for n in httpx.get(server.url + "/v1/posteriors/nodes", headers=VIEW).json()
    }
    values = [expected[i] for i in ids]
    assert values == sorted(values, reverse=True)
    assert p.get_attribute("#node-table th[data-key='expected_customers']", "aria-sort") == (
        "descending"
    )


def test_a_lost_stream_shows_in_the_badge_and_reconnects(page: Page, server: Server) -> None:
    opened: list[int] = []

    def handler(ws: Any) -> None:
        opened.append(len(opened))
        if len(opened) == 1:
            ws.close()  # the first connection is dropped at once
        else:
            ws.connect_to_server()

    page.page.route_web_socket("**/v1/stream", handler)
    page.page.goto(f"{server.url}/dashboard#token={VIEWER}")
    page.page.wait_for_selector("#status[data-state='polling']")
    assert "lost" in page.page.text_content("#status")
    page.page.wait_for_selector("#status[data-state='live']")
    assert len(opened) >= 2


def test_without_the_stream_the_page_polls(page: Page, server: Server) -> None:
    page.page.route_web_socket("**/v1/stream", lambda ws: ws.close())
    page.page.goto(f"{server.url}/dashboard#token={VIEWER}")
    page.page.wait_for_selector("#map[data-updates]", state="attached")
    link = _network(server)["links"][11]["id"]
    stroke, _level = _link_state(page.page, link)
    _observe(server, "poller", link, pedestrians=1, window_s=900.0, event_time=90.0)
    _wait_for_new_stroke(page.page, link, stroke)
    assert page.page.get_attribute("#status", "data-state") == "polling"


def test_a_new_city_scale_network_is_drawn_whole_and_updated(
    browser: Any, tmp_path_factory: pytest.TempPathFactory
) -> None:
    net = random_city_network(2000, rng=np.random.default_rng(3)).to_dict()
    tmp = tmp_path_factory.mktemp("dashboard-city")
    with Server(f"sqlite:///{tmp / 'hailfleet.db'}", ADMIN, env=_ENV, log_dir=tmp) as srv:
        p = Page(browser, srv.url)
        try:
            page = p.open()
            assert page.get_attribute("#map", "data-nodes-drawn") == str(
                len(_network(srv)["nodes"])
            )
            start = time.monotonic()
            r = httpx.put(
                srv.url + "/v1/network", json={**net, "name": "city"}, headers=srv.admin, timeout=60
            )
            assert r.status_code == 200, r.text
            put = time.monotonic() - start
            page.wait_for_selector("#map[data-nodes-drawn='2000']", state="attached")
            redrawn = time.monotonic() - start
            assert page.get_attribute("#map", "data-links-drawn") == str(len(net["links"]))
            assert page.locator("#links line").count() == len(net["links"])
            assert page.locator("#nodes circle").count() == 2000
            assert page.locator("#node-table tbody tr").count() == 2000
            link = net["links"][100]["id"]
            stroke, _level = _link_state(page, link)
            _observe(srv, "city", link, pedestrians=2, window_s=600.0, event_time=10.0)
            _wait_for_new_stroke(page, link, stroke)
            # Figures for the report, not pass/fail.
            apply_ms = page.get_attribute("#map", "data-apply-ms")
            draw_ms = page.get_attribute("#map", "data-draw-ms")
            print(
                f"city network: PUT in {put:.2f} s, drawn {redrawn - put:.2f} s later "
                f"(the drawing itself {draw_ms} ms), "
                f"an update styled in {apply_ms} ms"
            )
            assert p.errors == []
        finally:
            p.close()


def test_the_page_reads_with_the_token_of_its_fragment_and_forgets_the_url(
    browser: Any, server: Server
) -> None:
    assert httpx.get(server.url + "/v1/network").status_code == 401  # closed by default
    p = Page(browser, server.url)
    try:
        p.page.goto(server.url + "/dashboard")
        p.page.wait_for_selector("#status[data-state='refused']")
        assert "token" in p.page.text_content("#status")
        p.page.goto("about:blank")  # else only the fragment changes: no new load
        p.errors.clear()  # the refused reads above
        p.page.goto(f"{server.url}/dashboard#token={VIEWER}")
        p.page.wait_for_selector("#status[data-state='live']")
        p.page.wait_for_selector("#map[data-updates]", state="attached")
        nodes = httpx.get(server.url + "/v1/network", headers=VIEW).json()["nodes"]
        assert p.page.get_attribute("#map", "data-nodes-drawn") == str(len(nodes))
        # The token left the address bar (and so the history) before anything was read.
        assert VIEWER not in p.page.url
        assert p.page.evaluate("history.length") >= 1
        assert p.page.evaluate("sessionStorage.getItem('hailfleet.token')") == VIEWER
        # A reload keeps reading, from this tab's storage.
        p.page.reload()
        p.page.wait_for_selector("#status[data-state='live']")
        assert p.errors == []
    finally:
        p.close()


def test_a_token_that_may_not_read_is_shown_as_refused(browser: Any, server: Server) -> None:
    p = Page(browser, server.url)
    try:
        p.page.goto(f"{server.url}/dashboard#token=not-a-token")
        p.page.wait_for_selector("#status[data-state='refused']")
        assert "not-a-token" not in p.page.url
    finally:
        p.close()
