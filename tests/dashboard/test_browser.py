"""The dashboard in a real browser: Debian's Chromium driven by Playwright, against a real
``hailfleet serve`` process on a free loopback port with its own SQLite database.

Skipped only when ``/usr/bin/chromium`` (or Playwright) is missing outside CI; ``.ci/run`` and
the Makefile install Chromium, so in CI (``CI`` set) a missing browser fails instead.
"""

from __future__ import annotations

import math
import re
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

ADMIN = "dashboard-test-admin"
VIEWER = "dashboard-test-viewer"
VIEW = {"Authorization": f"Bearer {VIEWER}"}
_ENV = {"HAILFLEET_VIEWER_TOKEN": VIEWER}
WAIT_MS = 15_000
"""Bound on every wait for the page (except where the issue sets one)."""

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One service (the default paper-campus network) for the module's tests."""
    tmp = tmp_path_factory.mktemp("dashboard-server")
    with Server(f"sqlite:///{tmp / 'hailfleet.db'}", ADMIN, env=_ENV, log_dir=tmp) as srv:
        yield srv


@pytest.fixture(scope="module")
def fleet_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A service whose plans keep shuttles waiting from their first report (the flat prior
    and the chance-constrained planner, as tests/conftest.py's settings), for the tests of
    the fleet's states; each test's event times come after the previous test's."""
    tmp = tmp_path_factory.mktemp("dashboard-fleet-server")
    env = {
        **_ENV,
        "HAILFLEET_PRIOR_LINK_ALPHA": "1",
        "HAILFLEET_PLANNER": "chance_constrained",
    }
    with Server(f"sqlite:///{tmp / 'hailfleet.db'}", ADMIN, env=env, log_dir=tmp) as srv:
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

    def open(self, fragment: str = "") -> Any:
        """Load the dashboard from ``/`` with the viewer token (and `fragment`, e.g.
        ``"&quiet=2"``) and wait for its first update."""
        self.page.goto(f"{self.url}/#token={VIEWER}{fragment}")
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
    # Every state the badge shows, as it changes: on a slow machine the page can be live again
    # between a wait for "polling" and a read of the badge's text.
    page.page.add_init_script(_RECORD_STATUSES)
    page.page.goto(f"{server.url}/dashboard#token={VIEWER}")
    page.page.wait_for_selector("#status[data-state='live']")
    shown = page.page.evaluate("window.__statuses")
    assert any(state == "polling" and "lost" in text for state, text in shown), shown
    assert len(opened) >= 2


_RECORD_STATUSES = """
window.__statuses = [];
document.addEventListener("DOMContentLoaded", () => {
  const badge = document.getElementById("status");
  const note = () => window.__statuses.push([badge.dataset.state, badge.textContent]);
  note();
  new MutationObserver(note).observe(
    badge, {attributes: true, childList: true, characterData: true, subtree: true});
});
"""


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


# -- issue 16: the dashboard as an operations screen ------------------------------------------

RATE_BREAKS = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
"""The fixed class bounds of a link's colour, pedestrians per minute (dashboard.js)."""
RATE_COLOURS = ["#d9d3cd", "#d4b9aa", "#c99982", "#ba7560", "#a44f42", "#842826", "#560510"]
PALETTE = [
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#e377c2",
    "#8c564b",
    "#bcbd22",
    "#393b79",
]
"""The shuttles' colours (dashboard.js)."""
NODE_CAP = 5.0


def _rgb(hex_colour: str) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgb({r}, {g}, {b})"


def _rate_class(per_minute: float) -> int:
    return sum(per_minute >= b for b in RATE_BREAKS)


def _spacing(net: dict[str, Any]) -> float:
    """The median drawn link length, which sizes every mark (as dashboard.js computes it)."""
    xy = {n["id"]: (n["x"], -n["y"]) for n in net["nodes"]}
    lengths = sorted(
        d
        for link in net["links"]
        if (d := math.dist(xy[link["origin"]], xy[link["destination"]])) > 0
    )
    return lengths[len(lengths) // 2]


def _radius(spacing: float, expected: float) -> float:
    return spacing * (0.05 + 0.17 * math.sqrt(min(max(expected, 0.0), NODE_CAP) / NODE_CAP))


def _status(node: str, t: float, state: str = "free") -> dict[str, Any]:
    return {"node": node, "state": state, "time": t}


def _fleet(server: Server) -> dict[str, dict[str, Any]]:
    body = httpx.get(server.url + "/v1/dashboard/fleet", headers=VIEW).json()
    return {v["id"]: v for v in body}


def _shot(p: Any, path: Path) -> None:
    p.screenshot(path=str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"screenshot: {path}")


def test_nodes_have_tooltips_and_labels_once_zoomed_in(
    page: Page, server: Server, tmp_path: Path
) -> None:
    p = page.open()
    node = _network(server)["nodes"][5]["id"]
    posterior = next(
        n
        for n in httpx.get(server.url + "/v1/posteriors/nodes", headers=VIEW).json()
        if n["node"] == node
    )
    assert p.is_hidden("#tooltip")
    p.hover(f'#nodes circle[data-node="{node}"]')
    p.wait_for_selector("#tooltip", state="visible")
    tip = p.text_content("#tooltip") or ""
    assert f"node {node}" in tip
    assert f"{posterior['expected_customers']:.2f} per horizon" in tip
    assert f"{posterior['rate_mean'] * 60:.2f} per min" in tip
    _shot(p, tmp_path / "tooltip.png")
    # Labels follow the zoom: none zoomed out, every node's once its neighbours are apart.
    label = f'#labels text[data-node="{node}"]'
    box = p.locator("#map").bounding_box()
    p.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    for _ in range(8):
        p.mouse.wheel(0, 120)  # out
    p.wait_for_selector("#map[data-labelled='false']", state="attached")
    assert p.is_hidden(label)
    assert p.is_hidden("#tooltip")  # the pointer left the node
    for _ in range(14):
        p.mouse.wheel(0, -120)  # in
    p.wait_for_selector("#map[data-labelled='true']", state="attached")
    p.dblclick("#map", position={"x": 5, "y": 5})  # back to the whole network
    p.wait_for_selector(label, state="visible")
    assert p.text_content(label) == node
    # Labels keep their size on screen whatever the zoom, painted above the shuttles' dots
    # (which fan out beside their node, where the label starts).
    height = p.locator(label).bounding_box()["height"]
    assert 8 <= height <= 20
    layers = p.evaluate("() => [...document.querySelector('#map').children].map((e) => e.id)")
    assert layers.index("labels") > layers.index("vehicles"), layers
    _shot(p, tmp_path / "labels.png")
    assert page.errors == []


def test_link_colours_and_node_sizes_follow_fixed_scales_shown_in_the_legend(
    page: Page, server: Server
) -> None:
    p = page.open()
    net = _network(server)
    links = httpx.get(server.url + "/v1/posteriors/links", headers=VIEW).json()
    drawn = {
        d["link"]: d
        for d in p.eval_on_selector_all(
            "#links line",
            "els => els.map(e => ({link: e.dataset.link, rate: +e.dataset.rate,"
            " stroke: getComputedStyle(e).stroke}))",
        )
    }
    for link in links:
        want = _rate_class(link["mean"] * 60)
        assert drawn[link["link"]]["rate"] == want, link
        assert drawn[link["link"]]["stroke"] == _rgb(RATE_COLOURS[want])
    # The colour bar names every bound and the unit.
    key = p.eval_on_selector_all("#link-key .bin", "els => els.map(e => e.textContent)")
    assert key == ["0", "0.01", "0.03", "0.1", "0.3", "1", "3+"]
    assert "pedestrians / min" in (p.text_content("#link-key") or "")
    # Node size is a function of the node's expected hails alone, not of the largest.
    spacing = _spacing(net)
    expected = {
        n["node"]: n["expected_customers"]
        for n in httpx.get(server.url + "/v1/posteriors/nodes", headers=VIEW).json()
    }
    radii = p.eval_on_selector_all(
        "#nodes circle", "els => els.map(e => [e.dataset.node, +e.getAttribute('r')])"
    )
    for node, r in radii:
        assert r == pytest.approx(_radius(spacing, expected[node]), abs=2e-3), node
    # The legend's reference sizes, labelled, in the map's proportions.
    refs = p.eval_on_selector_all(
        "#size-key circle", "els => els.map(e => [+e.dataset.expected, +e.getAttribute('r')])"
    )
    assert [e for e, _r in refs] == [0.1, 0.5, 1, 2, 5]
    labels = p.eval_on_selector_all("#size-key text", "els => els.map(e => e.textContent)")
    assert labels[:5] == ["0.1", "0.5", "1", "2", "5+"]
    ratios = [r / refs[-1][1] for _e, r in refs]
    assert ratios == pytest.approx([_radius(1, e) / _radius(1, 5) for e, _r in refs], rel=1e-2)
    # The other measure of a link: the share of its belief still the prior's.
    p.select_option("#link-measure", "prior")
    p.wait_for_selector("#link-key[data-mode='prior']", state="attached")
    assert "100% (prior only)" in (p.text_content("#link-key") or "")
    levels = p.eval_on_selector_all(
        "#links line", "els => els.map(e => [+e.dataset.level, getComputedStyle(e).stroke])"
    )
    low, high = (220, 214, 208), (128, 0, 0)
    for level, stroke in levels:
        rgb = [round(lo + (hi - lo) * level / 50) for lo, hi in zip(low, high, strict=True)]
        assert stroke == f"rgb({rgb[0]}, {rgb[1]}, {rgb[2]})"
    p.select_option("#link-measure", "rate")
    p.wait_for_selector("#link-key[data-mode='rate']", state="attached")
    assert page.errors == []


def test_streets_and_footpaths_are_drawn_differently(page: Page, server: Server) -> None:
    p = page.open()
    kinds = {link["id"]: link["kind"] for link in _network(server)["links"]}
    assert set(kinds.values()) == {"street", "path"}
    drawn = p.eval_on_selector_all(
        "#links line",
        "els => els.map(e => [e.dataset.link, e.getAttribute('class'),"
        " getComputedStyle(e).strokeDasharray])",
    )
    for link, cls, dashes in drawn:
        assert cls == kinds[link]
        assert (dashes == "none") == (kinds[link] == "street"), (link, dashes)
    legend = p.text_content("#legend-links") or ""
    assert "street" in legend and "footpath" in legend
    street, path = (
        p.eval_on_selector(sel, "e => getComputedStyle(e).strokeDasharray")
        for sel in ("#legend-links .g-street", "#legend-links .g-path")
    )
    assert street == "none" and path != "none"


def test_the_legend_names_every_mark(page: Page) -> None:
    p = page.open()
    legend = p.text_content("#legend") or ""
    for words in (
        "shuttle at its latest report",
        "waiting at a node",
        "driving to its wait node",
        "exploring: route still ahead",
        "serving a customer",
        "idle",
        "fanned out",
        "selected node",
        "expected hails per horizon",
        "street",
        "footpath",
    ):
        assert words in legend, words
    for glyph in ("g-vehicle", "g-wait-ring", "g-wait-line", "g-route", "g-serving", "g-idle"):
        assert p.locator(f"#legend-shuttles .{glyph}").count() >= 1, glyph


def test_the_selected_node_is_marked_in_no_shuttle_colour(
    page: Page, server: Server, tmp_path: Path
) -> None:
    p = page.open()
    nodes = _network(server)["nodes"]
    node, other = nodes[8]["id"], nodes[9]["id"]
    p.click(f'#nodes circle[data-node="{node}"]')
    p.wait_for_selector(f'#selection[data-node="{node}"] circle.ring', state="attached")
    p.mouse.move(2, 2)  # off the map: no hover colour
    shuttle_colours = {_rgb(c) for c in PALETTE}
    ring = p.eval_on_selector("#selection circle.ring", "e => getComputedStyle(e).stroke")
    assert ring not in shuttle_colours
    assert p.locator("#selection path.ticks").count() == 1
    fill = "e => getComputedStyle(e).fill"
    selected = p.eval_on_selector(f'#nodes circle[data-node="{node}"]', fill)
    assert selected == p.eval_on_selector(f'#nodes circle[data-node="{other}"]', fill)
    assert selected not in shuttle_colours
    row = p.eval_on_selector(
        f'#node-table tr[data-node="{node}"]', "e => getComputedStyle(e).backgroundColor"
    )
    r, g, b = (int(x) for x in re.findall(r"\d+", row)[:3])
    assert r == g == b, "a neutral grey, no shuttle's orange"
    _shot(p, tmp_path / "selected.png")
    p.click("#forecast-close")
    p.wait_for_selector("#selection circle", state="detached")
    assert page.errors == []


def test_the_clock_reads_hh_mm_ss_and_the_objective_has_its_unit(
    page: Page, server: Server
) -> None:
    vid, auth = _register(server, "clock")
    _post(server, vid, auth, {"seq": 1, "event_time": 75.0, "status": _status("n01", 75.0)})
    p = page.open()
    p.wait_for_selector("#clock[data-seconds]", state="attached")
    seconds = float(p.get_attribute("#clock", "data-seconds") or "nan")
    s = int(seconds)
    want = f"event time {s // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"
    assert p.text_content("#clock") == want
    assert re.fullmatch(r"event time \d\d:\d\d:\d\d", want)
    plan = httpx.get(server.url + "/v1/plan", headers=VIEW).json()
    assert plan["planner"] == DEFAULT_PLANNER == "pooled_served"
    objective = p.text_content("#plan dd[data-key='objective']") or ""
    assert "hails per horizon" in objective
    assert "than if they explored" in objective
    horizon = p.text_content("#plan dd[data-key='horizon']") or ""
    assert re.search(r"\d\d:\d\d:\d\d\u2013\d\d:\d\d:\d\d", horizon), horizon
    assert page.errors == []


def test_a_quiet_fleet_is_announced_until_a_shuttle_reports(
    page: Page, server: Server, tmp_path: Path
) -> None:
    vid, auth = _register(server, "quiet")
    _post(server, vid, auth, {"seq": 1, "event_time": 80.0, "status": _status("n02", 80.0)})
    p = page.open("&quiet=2")  # quiet after 2 s without a report
    assert VIEWER not in p.url and "quiet=2" in p.url
    p.wait_for_selector("#status[data-state='quiet']")
    assert "quiet" in (p.text_content("#status") or "")
    assert p.is_visible("#notice")
    assert "no shuttle has reported" in (p.text_content("#notice") or "")
    assert "stale" in (p.get_attribute("#clock", "class") or "")
    _shot(p, tmp_path / "quiet.png")
    _post(server, vid, auth, {"seq": 2, "event_time": 85.0, "status": _status("n03", 85.0)})
    p.wait_for_selector("#status[data-state='live']")
    assert p.is_hidden("#notice")
    assert page.errors == []


def test_each_shuttle_shows_what_it_is_doing(
    browser: Any, fleet_server: Server, tmp_path: Path
) -> None:
    nodes = [n["id"] for n in _network(fleet_server)["nodes"]]
    driver, waiter, carrier, newcomer = (
        _register(fleet_server, name) for name in ("driver", "waiter", "carrier", "newcomer")
    )
    _post(fleet_server, *driver, {"seq": 1, "event_time": 10.0, "status": _status(nodes[0], 10)})
    _post(fleet_server, *waiter, {"seq": 1, "event_time": 11.0, "status": _status(nodes[16], 11)})
    serving = _status(nodes[24], 12, "serving")
    _post(fleet_server, *carrier, {"seq": 1, "event_time": 12.0, "status": serving})
    url = f"{fleet_server.url}/v1/vehicles/%s/assignment"
    orders = {
        vid: httpx.get(url % vid, headers=auth).json() for vid, auth in (driver, waiter, carrier)
    }
    assert orders[driver[0]]["kind"] == orders[waiter[0]]["kind"] == "wait"
    target, spot = orders[driver[0]]["node"], orders[waiter[0]]["node"]
    # The driver reports from a node on its way, the waiter from its node: neither order moves.
    away = next(n for n in nodes if n not in (target, spot))
    _post(fleet_server, *driver, {"seq": 2, "event_time": 20.0, "status": _status(away, 20)})
    _post(fleet_server, *waiter, {"seq": 2, "event_time": 21.0, "status": _status(spot, 21)})
    fleet = _fleet(fleet_server)
    assert (fleet[driver[0]]["activity"], fleet[driver[0]]["activity_node"]) == ("driving", target)
    assert (fleet[waiter[0]]["activity"], fleet[waiter[0]]["activity_node"]) == ("waiting", spot)
    assert fleet[carrier[0]]["activity"] == "serving"
    assert fleet[newcomer[0]]["activity"] == "idle"

    p = Page(browser, fleet_server.url)
    try:
        page = p.open()
        texts = {
            driver[0]: f"driving to {target} (last report at {away})",
            waiter[0]: f"waiting at {spot}",
            carrier[0]: "serving a customer",
            newcomer[0]: "idle: no position yet",
        }
        for vid, text in texts.items():
            item = f'#fleet li[data-vehicle="{vid}"][data-activity="{fleet[vid]["activity"]}"]'
            page.wait_for_selector(item)
            assert text in (page.text_content(item) or ""), vid
        # On the map: the driver's dashed line and its target's ring; the waiter's ring
        # around itself; the carrier's diamond; the newcomer, nowhere.
        page.wait_for_selector(
            f'#routes circle.ring.target[data-vehicle="{driver[0]}"][data-target="{target}"]',
            state="attached",
        )
        page.wait_for_selector(
            f'#routes line.wait-line[data-vehicle="{driver[0]}"]', state="attached"
        )
        assert page.get_attribute(f'#vehicles [data-vehicle="{driver[0]}"]', "data-activity") == (
            "driving"
        )
        page.wait_for_selector(
            f'#routes circle.ring:not(.target)[data-vehicle="{waiter[0]}"]', state="attached"
        )
        mark = page.locator(f'#vehicles [data-vehicle="{carrier[0]}"]')
        assert mark.evaluate("e => e.tagName") == "rect"
        assert mark.get_attribute("data-activity") == "serving"
        assert page.locator(f'#vehicles [data-vehicle="{newcomer[0]}"]').count() == 0
        _shot(page, tmp_path / "fleet-states.png")
        assert p.errors == []
    finally:
        p.close()


def test_shuttles_at_one_node_are_fanned_out_with_a_count(
    browser: Any, fleet_server: Server, tmp_path: Path
) -> None:
    net = _network(fleet_server)
    taken = {v["node"] for v in _fleet(fleet_server).values()}
    node = next(n["id"] for n in net["nodes"] if n["id"] not in taken)
    five = [_register(fleet_server, f"stacked-{i}") for i in range(5)]
    for i, (vid, auth) in enumerate(five):
        t = 100.0 + i
        _post(fleet_server, vid, auth, {"seq": 1, "event_time": t, "status": _status(node, t)})
    p = Page(browser, fleet_server.url)
    try:
        page = p.open()
        badge = f'#vehicles g.badge[data-node="{node}"]'
        page.wait_for_selector(f'{badge}[data-count="5"]', state="attached")
        assert page.text_content(f"{badge} text") == "5"
        centres = []
        for vid, _auth in five:
            box = page.eval_on_selector(
                f'#vehicles [data-vehicle="{vid}"]',
                "e => { const b = e.getBBox(); return [b.x + b.width / 2, b.y + b.height / 2]; }",
            )
            centres.append(box)
        x, y = next((n["x"], -n["y"]) for n in net["nodes"] if n["id"] == node)
        spacing = _spacing(net)
        distances = [math.dist(c, (x, y)) for c in centres]
        # Each on a circle around the node, none on top of another.
        assert max(distances) == pytest.approx(min(distances), rel=1e-3)
        assert 0.2 * spacing < distances[0] < 0.6 * spacing
        gaps = [math.dist(a, b) for i, a in enumerate(centres) for b in centres[i + 1 :]]
        assert min(gaps) > 0.2 * spacing
        _shot(page, tmp_path / "stacked.png")
        assert p.errors == []
    finally:
        p.close()


def test_the_hails_chart_starts_at_horizon_0_with_served_and_expected(
    browser: Any, fleet_server: Server, tmp_path: Path
) -> None:
    vid, auth = _register(fleet_server, "picker")
    node = _network(fleet_server)["nodes"][3]["id"]
    pickups = [{"node": node, "time": 650.0}, {"node": node, "time": 660.0}]
    _post(fleet_server, vid, auth, {"seq": 1, "event_time": 700.0, "pickups": pickups})
    hails = httpx.get(fleet_server.url + "/v1/dashboard/hails", headers=VIEW).json()
    assert [h["horizon"] for h in hails[:3]] == [0, 1, 2]
    assert [h["served"] for h in hails[:3]] == [0, 0, 2]
    p = Page(browser, fleet_server.url)
    try:
        page = p.open()
        page.wait_for_selector("#hails-chart[data-first='0']", state="attached")
        assert page.text_content("#hails-chart text[data-horizon='0']") == "horizon 0"
        bar = "#hails-chart rect.chart-bar[data-horizon='2']"
        assert page.get_attribute(bar, "data-served") == "2"
        assert float(page.get_attribute(bar, "height") or 0) > 0
        assert page.get_attribute("#hails-chart rect.chart-bar[data-horizon='0']", "height") == "0"
        # The expected customers of the horizon the page saw begin, drawn with the served.
        page.wait_for_selector("#hails-chart path.chart-expected", state="attached")
        assert int(page.get_attribute("#hails-chart", "data-expected") or 0) >= 1
        key = page.text_content("#hails-key") or ""
        assert "served" in key and "expected" in key
        # The chance-constrained plan's objective and its unit.
        objective = page.text_content("#plan dd[data-key='objective']") or ""
        assert "customers²" in objective and "η = 0.9" in objective
        _shot(page, tmp_path / "hails.png")
        assert p.errors == []
    finally:
        p.close()
