"""The committed OpenAPI document: what the app serves, rendered deterministically."""

from __future__ import annotations

import json

from app.main import create_app
from app.settings import Settings

__all__ = ["openapi_text"]


def openapi_text() -> str:
    """The app's OpenAPI document as sorted, indented JSON (no database is touched)."""
    app = create_app(Settings(database_url="sqlite://"), migrate_on_start=False)
    return json.dumps(app.openapi(), indent=2, sort_keys=True) + "\n"
