"""Swagger UI and ReDoc, vendored: what ``/docs`` and ``/redoc`` load, from the package itself.

The pages used to load their scripts from a CDN and were blank without one.  The files are
copied unchanged from the npm packages :data:`SWAGGER_UI` and :data:`REDOC` (with their licence
files); ``README.md`` in this directory says where each file comes from and how to update them,
and :data:`ASSETS` lists every file with its media type and SHA-256 (a test checks the files
against it).  :mod:`app.docs_assets.endpoints` serves them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Final

__all__ = ["ASSETS", "REDOC", "SWAGGER_UI", "Asset", "read"]

SWAGGER_UI: Final = "swagger-ui-dist@5.36.0"
"""The npm package the Swagger UI files come from (Apache-2.0)."""
REDOC: Final = "redoc@2.5.4"
"""The npm package the ReDoc file comes from (MIT); its 2.x line is what FastAPI's page is
written for."""

_JS = "text/javascript; charset=utf-8"
_TEXT = "text/plain; charset=utf-8"


@dataclass(frozen=True)
class Asset:
    """A vendored file: its media type and the SHA-256 of its bytes as published."""

    media_type: str
    sha256: str


ASSETS: Final[Mapping[str, Asset]] = {
    "swagger-ui/swagger-ui-bundle.js": Asset(
        _JS, "b164c5a22535e40dae08c00271674a67e437ec195098c55fcedf8ffac7ac3c88"
    ),
    "swagger-ui/swagger-ui.css": Asset(
        "text/css; charset=utf-8",
        "7eb9f5a125e4bc9b3f0b71869b66d1a3d7c501f972f53d44ef91c2ae6c5bda5e",
    ),
    "swagger-ui/favicon-32x32.png": Asset(
        "image/png", "3ed612f41e050ca5e7000cad6f1cbe7e7da39f65fca99c02e99e6591056e5837"
    ),
    "swagger-ui/LICENSE": Asset(
        _TEXT, "cfc7749b96f63bd31c3c42b5c471bf756814053e847c10f3eb003417bc523d30"
    ),
    "swagger-ui/NOTICE": Asset(
        _TEXT, "0d20d1adef18aee3f40dd258172155521ce702ac445cb5f7b7d60ed32dad2fb2"
    ),
    "swagger-ui/swagger-ui-bundle.js.LICENSE.txt": Asset(
        _TEXT, "37eb6e7e59aed57b2c1acf076574b818ea07b74265717e0bd67b59e0baf9abbb"
    ),
    "redoc/redoc.standalone.js": Asset(
        _JS, "dcaf76612bc4a3fbcc923a8966dee2f6146a5f32e5ce1b6f02dd60cbbf89500b"
    ),
    "redoc/redoc.standalone.js.LICENSE.txt": Asset(
        _TEXT, "eed602ec32e00b2b9df1984fbcc26a687b1b3193ec01961389c4b8439e6edf73"
    ),
    "redoc/LICENSE": Asset(
        _TEXT, "d3026d549cf68ab7355bcfa85877bf8f845b3334a7efbfdc63936432fb34ff0e"
    ),
}
"""Every vendored file, by its path in this directory (``package/name``)."""


@cache
def read(path: str) -> tuple[bytes, str]:
    """The bytes of the vendored file at `path` (a key of :data:`ASSETS`) and their ETag.

    Read from the installed package once per process; the ETag is the bytes' SHA-256.

    Raises
    ------
    KeyError
        `path` is not a vendored file.
    """
    if path not in ASSETS:
        raise KeyError(path)
    package, name = path.split("/")
    data = resources.files(__name__).joinpath(package, name).read_bytes()
    return data, f'"{hashlib.sha256(data).hexdigest()}"'
