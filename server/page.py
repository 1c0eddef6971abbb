"""The camera-setup page: ``GET /ui/`` (``/`` and ``/ui`` redirect there), static files of ``server/ui``, and
``/favicon.ico`` (the page's ``ui/favicon.svg``, for the browsers that ask the root for it).

The page shows what a camera calibration does to the planner before the robot moves: the source frame with
the projected metre grid and horizon, the canonical view (``POST /v1/canonicalize``) with the same grid and
the expected horizon row c~y, the plan (``POST /v1/plan``) and a bird's-eye view. Every model number it uses
comes from ``GET /v1/model``; its ground projection is ``ui/geometry.js`` (checked against the runtime by
``tests/server/test_ui.py``). It opens on the shipped example (``ui/example.jpg``, ``ui/example.json``: a copy
of ``examples/outdoor_path``, so an installed package without the repository has one).

The page and its assets are open like ``/healthz`` even with ``CANONNAV_API_TOKEN`` set: a browser cannot
attach a bearer token to a page load, and the files hold no data and no secret. Every API call the page makes
sends the token the user types in. The trusted-host check applies to the page as to every path. The files
are served with a Content-Security-Policy that allows only this origin (no CDN, nothing sent elsewhere).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.responses import Response
from starlette.types import Scope

__all__ = ["PAGE_PATHS", "PAGE_URL", "UI_DIR", "install_page"]

UI_DIR = Path(__file__).with_name("ui")
PAGE_URL = "/ui"
FAVICON = UI_DIR / "favicon.svg"
PAGE_PATHS = frozenset({"/", "/favicon.ico", PAGE_URL, f"{PAGE_URL}/",
                        *(f"{PAGE_URL}/{f.name}" for f in UI_DIR.iterdir())})
"""Paths that need no token (the page and its files; the API calls it makes do)."""
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
                               "frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",  # a new package version serves new files at once
}


class PageFiles(StaticFiles):
    """StaticFiles (``index.html`` for the folder) with the page's security headers."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        response = await super().get_response(path, scope)
        response.headers.update(SECURITY_HEADERS)
        return response


def install_page(app: FastAPI) -> None:
    """Mount ``server/ui`` at ``/ui``, redirect ``/`` there (the Router redirects ``/ui`` to ``/ui/``), and
    answer ``/favicon.ico`` with the page's icon (an SVG: every current browser takes one by its content type)."""

    @app.get("/", include_in_schema=False)
    async def root() -> RedirectResponse:
        return RedirectResponse("ui/", status_code=307)  # relative: works behind a proxy's root_path

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon() -> FileResponse:
        return FileResponse(FAVICON, media_type="image/svg+xml", headers=SECURITY_HEADERS)

    app.mount(PAGE_URL, PageFiles(directory=UI_DIR, html=True), name="ui")
