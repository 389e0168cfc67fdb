"""``/docs`` (Swagger UI), ``/redoc`` (ReDoc) and ``/docs/assets/...``, the files they load.

FastAPI's own pages, with every URL on this service: the scripts, style sheet and icon come
from :mod:`app.docs_assets` (no CDN, no web fonts), so the pages work offline, and their
``Content-Security-Policy`` keeps the browser from asking any other host for anything.  Like
``/openapi.json`` they are public (none of these is in the document itself); "Authorize" in
Swagger UI takes a bearer token for the operations that need one, as the document declares.
"""

from __future__ import annotations

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, Response

from app.docs_assets import ASSETS, read
from app.errors import NotFound

__all__ = ["ASSET_PATH", "content_security_policy", "router"]

ASSET_PATH = "/docs/assets"
"""Where the vendored files are served: ``/docs/assets/<package>/<name>``."""


def content_security_policy(*, eval_allowed: bool = False) -> str:
    """A page's ``Content-Security-Policy``: nothing from another host.

    ReDoc's side menu shows Redocly's logo from their CDN; the browser does not even ask for
    it.  Both pages start from an inline script (FastAPI's) and inject style elements; ReDoc's
    schema compiler (ajv) generates code, hence `eval_allowed` for its page only.

    >>> "https:" in content_security_policy() or "'unsafe-eval'" in content_security_policy()
    False
    """
    script = "script-src 'self' 'unsafe-inline'" + (" 'unsafe-eval'" if eval_allowed else "")
    return "; ".join(
        [
            "default-src 'self'",
            script,
            "style-src 'self' 'unsafe-inline'",
            "img-src 'self' data: blob:",
            "font-src 'self' data:",
            "worker-src 'self' blob:",
            "connect-src 'self'",
            "frame-ancestors 'self'",
        ]
    )


router = APIRouter(include_in_schema=False)


def _root(request: Request) -> str:
    """The path the service is mounted under (uvicorn's ``--root-path``), for absolute URLs."""
    root: str = request.scope.get("root_path", "")
    return root.rstrip("/")


def _app(request: Request) -> FastAPI:
    app: FastAPI = request.app
    return app


def _secured(page: HTMLResponse, *, eval_allowed: bool = False) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = content_security_policy(eval_allowed=eval_allowed)
    page.headers["Cache-Control"] = "no-cache"
    return page


@router.get("/docs")
async def swagger_ui(request: Request) -> HTMLResponse:
    """Swagger UI on this service's OpenAPI document."""
    app, root = _app(request), _root(request)
    assets = f"{root}{ASSET_PATH}/swagger-ui"
    return _secured(
        get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}",
            title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{assets}/swagger-ui-bundle.js",
            swagger_css_url=f"{assets}/swagger-ui.css",
            swagger_favicon_url=f"{assets}/favicon-32x32.png",
            oauth2_redirect_url=None,  # bearer tokens only: no OAuth2 flow to return from
            swagger_ui_parameters=app.swagger_ui_parameters,
        )
    )


@router.get("/redoc")
async def redoc(request: Request) -> HTMLResponse:
    """ReDoc on this service's OpenAPI document."""
    app, root = _app(request), _root(request)
    return _secured(
        get_redoc_html(
            openapi_url=f"{root}{app.openapi_url}",
            title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{ASSET_PATH}/redoc/redoc.standalone.js",
            redoc_favicon_url=f"{root}{ASSET_PATH}/swagger-ui/favicon-32x32.png",
            with_google_fonts=False,
        ),
        eval_allowed=True,
    )


def _matches(if_none_match: str | None, etag: str) -> bool:
    """Whether an ``If-None-Match`` header names `etag` (weakly, as RFC 9110 compares)."""
    if not if_none_match:
        return False
    tags = {tag.strip().removeprefix("W/") for tag in if_none_match.split(",")}
    return "*" in tags or etag in tags


@router.get(ASSET_PATH + "/{package}/{name}")
def docs_asset(package: str, name: str, request: Request) -> Response:
    """A vendored file, revalidated on every use (``no-cache``; 304 while its ETag holds)."""
    path = f"{package}/{name}"
    if path not in ASSETS:
        raise NotFound(f"no documentation asset {path!r}", field="name")
    data, etag = read(path)
    headers = {"ETag": etag, "Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"}
    if _matches(request.headers.get("if-none-match"), etag):
        return Response(status_code=304, headers=headers)
    return Response(data, media_type=ASSETS[path].media_type, headers=headers)
