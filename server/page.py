"""The camera-setup page: ``GET /ui/`` (``/`` and ``/ui`` redirect there), static files of ``server/ui``.

The page shows what a camera calibration does to the planner before the robot moves: the source frame with
the projected metre grid and horizon, the canonical view (``POST /v1/canonicalize``) with the same grid and
the expected horizon row c~y, the plan (``POST /v1/plan``) and a bird's-eye view. Every model number it uses
comes from ``GET /v1/model``; its ground projection is ``ui/geometry.js`` (checked against the runtime by
``tests/server/test_ui.py``).

The page and its assets are open like ``/healthz`` even with ``CANONNAV_API_TOKEN`` set: a browser cannot
attach a bearer token to a page load, and the files hold no data and no secret. Every API call the page makes
sends the token the user types in. The trusted-host check applies to the page as to every path. The files
are served with a Content-Security-Policy that allows only this origin (no CDN, nothing sent elsewhere).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.responses import Response
from starlette.types import Scope

__all__ = ["PAGE_PATHS", "PAGE_URL", "UI_DIR", "install_page"]

UI_DIR = Path(__file__).with_name("ui")
PAGE_URL = "/ui"
PAGE_PATHS = frozenset({"/", PAGE_URL, f"{PAGE_URL}/", *(f"{PAGE_URL}/{f.name}" for f in UI_DIR.iterdir())})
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
    """Mount ``server/ui`` at ``/ui`` and redirect ``/`` there (the Router redirects ``/ui`` to ``/ui/``)."""

    @app.get("/", include_in_schema=False)
    async def root() -> RedirectResponse:
        return RedirectResponse("ui/", status_code=307)  # relative: works behind a proxy's root_path

    app.mount(PAGE_URL, PageFiles(directory=UI_DIR, html=True), name="ui")
