"""Settings: what is refused at start-up, and why."""

from __future__ import annotations

import importlib.util

import pytest
from pydantic import ValidationError

from app.settings import Settings


def test_an_unknown_database_is_refused() -> None:
    with pytest.raises(ValidationError, match="sqlite:// or postgresql"):
        Settings(database_url="mysql://db")


def test_postgresql_without_its_driver_says_what_to_install(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "psycopg" else real(name, *a)
    )
    with pytest.raises(ValidationError, match=r"hailfleet\[postgres\]"):
        Settings(database_url="postgresql+psycopg://u@127.0.0.1/db")
    Settings(database_url="sqlite:///x.db")  # SQLite needs nothing more


def test_the_viewer_token_must_differ_from_the_admin_token() -> None:
    with pytest.raises(ValidationError, match="viewer_token must differ"):
        Settings(database_url="sqlite://", admin_token="same", viewer_token="same")
    assert Settings(database_url="sqlite://", admin_token="a", viewer_token="b").open_reads is False
