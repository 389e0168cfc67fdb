"""``/docs`` and ``/redoc`` load nothing from another host, and the files they load are served
from the package: as published, with their media types, to anyone (no token)."""

from __future__ import annotations

import fnmatch
import hashlib
import re
import tomllib
from collections.abc import Iterator
from html.parser import HTMLParser
from importlib import resources
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.docs_assets import ASSETS, REDOC, SWAGGER_UI
from app.main import create_app
from tests.conftest import make_settings

ROOT = Path(__file__).resolve().parents[2]
PAGES = ["/docs", "/redoc"]
MEDIA_TYPES = {
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".png": "image/png",
}


@pytest.fixture(params=[False, True], ids=["closed-reads", "open-reads"])
def docs_client(request: pytest.FixtureRequest) -> Iterator[TestClient]:
    """The app, no database touched (the pages and their files read none); no token is sent."""
    app = create_app(make_settings("sqlite://", open_reads=request.param), migrate_on_start=False)
    yield TestClient(app)


class _Urls(HTMLParser):
    """Every ``src``, ``href`` and ``spec-url`` of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.urls += [v for k, v in attrs if k in ("src", "href", "spec-url") and v is not None]


def _urls(html: str) -> list[str]:
    parser = _Urls()
    parser.feed(html)
    # Swagger UI is given its document in the inline script.
    return parser.urls + re.findall(r"\burl: '([^']+)'", html)


@pytest.mark.parametrize("page", PAGES)
def test_a_page_names_only_urls_on_this_service(docs_client: TestClient, page: str) -> None:
    r = docs_client.get(page)
    assert r.status_code == 200
    assert r.headers["content-type"] == "text/html; charset=utf-8"
    assert "://" not in r.text, r.text  # no http(s) (or other scheme's) URL at all
    urls = _urls(r.text)
    assert "/openapi.json" in urls
    assert len(urls) >= 3, urls  # the document, a script, the icon
    for url in urls:
        assert url.startswith("/") and not url.startswith("//"), url


@pytest.mark.parametrize("page", PAGES)
def test_what_a_page_loads_is_served_with_its_media_type(
    docs_client: TestClient, page: str
) -> None:
    for url in _urls(docs_client.get(page).text):
        r = docs_client.get(url)
        assert r.status_code == 200, url
        if url == "/openapi.json":
            assert r.headers["content-type"] == "application/json"
            assert r.json()["paths"]
            continue
        assert r.headers["content-type"] == MEDIA_TYPES[Path(url).suffix], url
        assert r.headers["x-content-type-options"] == "nosniff"
        assert (
            r.content == (ROOT / "app" / url.replace("/docs/assets/", "docs_assets/")).read_bytes()
        )


@pytest.mark.parametrize("page", PAGES)
def test_a_page_forbids_the_browser_other_hosts(docs_client: TestClient, page: str) -> None:
    policy = docs_client.get(page).headers["content-security-policy"]
    directives = dict(d.strip().split(" ", 1) for d in policy.split(";"))
    assert directives["default-src"] == "'self'"
    for name, sources in directives.items():
        assert "http" not in sources and "*" not in sources, (name, sources)
    # Only ReDoc's page may generate code (its schema compiler does).
    assert ("'unsafe-eval'" in directives["script-src"]) == (page == "/redoc")


def test_the_pages_follow_the_mount_path() -> None:
    """Behind a proxy that mounts the service under a path, every URL carries it."""
    app = create_app(make_settings("sqlite://"), migrate_on_start=False)
    client = TestClient(app, root_path="/hailfleet")
    for page in PAGES:
        urls = _urls(client.get(page).text)
        assert urls and all(url.startswith("/hailfleet/") for url in urls), urls


def test_the_licences_are_served_next_to_the_files(docs_client: TestClient) -> None:
    for path in ("swagger-ui/LICENSE", "swagger-ui/NOTICE", "redoc/LICENSE"):
        r = docs_client.get(f"/docs/assets/{path}")
        assert r.status_code == 200
        assert r.headers["content-type"] == "text/plain; charset=utf-8"
    assert "Apache License" in docs_client.get("/docs/assets/swagger-ui/LICENSE").text
    assert "MIT License" in docs_client.get("/docs/assets/redoc/LICENSE").text
    # The bundles point at their third-party notices by a relative name: it resolves.
    bundle = docs_client.get("/docs/assets/redoc/redoc.standalone.js").text
    assert "see redoc.standalone.js.LICENSE.txt" in bundle[:200]
    assert docs_client.get("/docs/assets/redoc/redoc.standalone.js.LICENSE.txt").status_code == 200


def test_an_unchanged_file_is_not_sent_again(docs_client: TestClient) -> None:
    url = "/docs/assets/swagger-ui/swagger-ui-bundle.js"
    first = docs_client.get(url)
    etag = first.headers["etag"]
    assert first.headers["cache-control"] == "no-cache"
    for sent in (etag, f"W/{etag}", f'"other", {etag}', "*"):
        again = docs_client.get(url, headers={"If-None-Match": sent})
        assert again.status_code == 304, sent
        assert again.content == b""
        assert again.headers["etag"] == etag
    assert docs_client.get(url, headers={"If-None-Match": '"other"'}).status_code == 200


@pytest.mark.parametrize(
    "path", ["swagger-ui/index.html", "redoc/redoc.standalone.js.map", "docs_assets/__init__.py"]
)
def test_anything_else_is_404_in_the_error_shape(docs_client: TestClient, path: str) -> None:
    r = docs_client.get(f"/docs/assets/{path}")
    assert r.status_code == 404
    assert r.json()["error"] == "not_found"


def test_the_default_cdn_pages_are_gone(docs_client: TestClient) -> None:
    assert docs_client.get("/docs/oauth2-redirect").status_code == 404
    paths = docs_client.get("/openapi.json").json()["paths"]
    assert not any(path.startswith(("/docs", "/redoc")) for path in paths)


# -- the vendored files ---------------------------------------------------------------------


def test_the_vendored_files_are_the_published_ones() -> None:
    """Unchanged from the npm packages (their SHA-256 as listed), and nothing else is there."""
    base = resources.files("app.docs_assets")
    for path, asset in ASSETS.items():
        data = base.joinpath(*path.split("/")).read_bytes()
        assert hashlib.sha256(data).hexdigest() == asset.sha256, path
    on_disk = {
        f"{d.name}/{f.name}"
        for d in (ROOT / "app" / "docs_assets").iterdir()
        if d.is_dir() and d.name != "__pycache__"
        for f in d.iterdir()
    }
    assert on_disk == set(ASSETS)


def test_the_notice_names_each_package_version_and_licence() -> None:
    notice = (ROOT / "app" / "docs_assets" / "README.md").read_text()
    for package, licence in ((SWAGGER_UI, "Apache-2.0"), (REDOC, "MIT")):
        name, version = package.rsplit("@", 1)
        assert f"`{name}`" in notice and version in notice and licence in notice, package
        assert f"{package}`: `sha512-" in notice, package  # the tarball's integrity
    assert "## Updating" in notice


def test_the_wheel_ships_every_vendored_file() -> None:
    """``pyproject.toml``'s package-data covers each file (and the notice)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["package-data"]["app.docs_assets"]
    for path in [*ASSETS, "README.md"]:
        assert any(fnmatch.fnmatch(path, p) for p in patterns), path
