"""Shared fixtures: a fresh, migrated database per test, on SQLite and (when configured) PostgreSQL.

PostgreSQL runs whenever ``HAILFLEET_TEST_POSTGRES_URL`` is set (``.ci/run`` sets it), e.g.
``postgresql+psycopg://postgres@127.0.0.1:5432/test``.  Migrations are applied once per session
to a template database; each test gets ``CREATE DATABASE ... TEMPLATE`` of it, which is fast
and fully isolated.  On SQLite each test migrates a new file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.engine import make_url

from app import migrate
from app.main import create_app
from app.settings import Settings
from tests.e2e.server import admin_exec, scratch_postgres

ADMIN = "test-admin-token"
VIEWER = "test-viewer-token"
VIEW = {"Authorization": f"Bearer {VIEWER}"}
PG_ENV = "HAILFLEET_TEST_POSTGRES_URL"
_TEMPLATE = f"hailfleet_template_{os.getpid()}"


def _pg_admin_url() -> str | None:
    return os.environ.get(PG_ENV) or None


@pytest.fixture(scope="session")
def _pg_template() -> Iterator[str | None]:
    base = _pg_admin_url()
    if base is None:
        yield None
        return
    admin_exec(base, f'DROP DATABASE IF EXISTS "{_TEMPLATE}"')
    admin_exec(base, f'CREATE DATABASE "{_TEMPLATE}"')
    migrate.upgrade(make_url(base).set(database=_TEMPLATE).render_as_string(hide_password=False))
    yield base
    admin_exec(base, f'DROP DATABASE IF EXISTS "{_TEMPLATE}" WITH (FORCE)')


def fresh_database(kind: str, tmp_path: Path, template: str | None) -> Iterator[str]:
    """Yield the URL of a new, migrated database of `kind` ("sqlite" or "postgres")."""
    if kind == "sqlite":
        url = f"sqlite:///{tmp_path / 'hailfleet.db'}"
        migrate.upgrade(url)
        yield url
        return
    if template is None:
        pytest.skip(f"{PG_ENV} is not set")
    yield from scratch_postgres(template, "hailfleet_test", template=_TEMPLATE)


@pytest.fixture(params=["sqlite", "postgres"])
def database_url(
    request: pytest.FixtureRequest, tmp_path: Path, _pg_template: str | None
) -> Iterator[str]:
    """A fresh migrated database, once per backend."""
    yield from fresh_database(request.param, tmp_path, _pg_template)


@pytest.fixture
def sqlite_url(tmp_path: Path) -> Iterator[str]:
    """A fresh migrated SQLite database (for tests that need only one backend)."""
    yield from fresh_database("sqlite", tmp_path, None)


def make_settings(url: str, **overrides: object) -> Settings:
    """Test settings.  Unless overridden, the link prior is the flat ``Gamma(1, 60 s)`` (every
    node looks busy, so vehicles are told to wait from their first report, which most service
    tests need) and the planner the paper's chance-constrained one, whose plans the service
    tests spell out; the service's exploring prior and default planner have tests of their
    own."""
    overrides.setdefault("prior_link_alpha", 1.0)
    overrides.setdefault("planner", "chance_constrained")
    overrides.setdefault("viewer_token", VIEWER)
    return Settings(database_url=url, admin_token=ADMIN, **overrides)  # type: ignore[arg-type]


@pytest.fixture
def settings(database_url: str) -> Settings:
    return make_settings(database_url)


class ViewerClient(TestClient):
    """A test client whose GETs without an ``Authorization`` header read as the viewer (as a
    dashboard does: reads need a token by default); every other request goes as given."""

    def get(self, url: Any, **kwargs: Any) -> Any:
        headers = dict(kwargs.pop("headers", None) or {})
        if not any(key.lower() == "authorization" for key in headers):
            headers.update(VIEW)
        return super().get(url, headers=headers, **kwargs)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """The app on a fresh database (migrations already applied), default network loaded; its
    GETs read as the viewer unless they say who they are (:class:`ViewerClient`)."""
    with ViewerClient(create_app(settings, migrate_on_start=False)) as c:
        yield c


@pytest.fixture
def admin() -> dict[str, str]:
    return {"Authorization": f"Bearer {ADMIN}"}


def register(client: TestClient, name: str = "shuttle") -> tuple[str, dict[str, str]]:
    """Register a vehicle; returns its id and authorization headers."""
    r = client.post(
        "/v1/vehicles", json={"name": name}, headers={"Authorization": f"Bearer {ADMIN}"}
    )
    assert r.status_code == 201, r.text
    body = r.json()
    return body["id"], {"Authorization": f"Bearer {body['token']}"}


# -- a real browser (tests/dashboard, tests/docs_assets) -------------------------------------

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


def _browser_unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason}, but CI must run the browser tests (.ci/run installs chromium)")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium (Debian's, driven by Playwright), shared by a module's tests; skipped
    when it is missing, except under CI (``CI`` set), where that fails."""
    if not os.access(CHROMIUM, os.X_OK):
        _browser_unavailable(f"{CHROMIUM} is not installed (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _browser_unavailable("playwright is not installed (pip install -e '.[dev]')")
    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()
