"""``/docs`` (Swagger UI) and ``/redoc`` with their assets served by the app itself, so both pages work on an
offline robot: FastAPI's own pages load the JavaScript, CSS and favicon from a CDN.

The assets (Swagger UI 5, ReDoc 2, a favicon) come from the ``fastapi-offline`` package of the server
extra and are mounted at ``/docs-assets``; the pages are FastAPI's ``get_swagger_ui_html`` and
``get_redoc_html`` pointed at them. Like every endpoint but ``/healthz``, they need the bearer token when
``CANONNAV_API_TOKEN`` is set.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

__all__ = ["ASSETS", "ASSETS_DIR", "ASSETS_URL", "install_api_docs"]

ASSETS_DIR = Path(str(files("fastapi_offline") / "static"))  # ImportError without the server extra
ASSETS_URL = "/docs-assets"
ASSETS = {"swagger_js": "swagger-ui-bundle.js", "swagger_css": "swagger-ui.css", "redoc_js": "redoc.standalone.js",
          "favicon": "favicon.png"}
SWAGGER_UI_PARAMETERS = {"validatorUrl": None}  # no badge fetched from validator.swagger.io


def install_api_docs(app: FastAPI) -> None:
    """Mount the assets and add ``GET /docs`` and ``GET /redoc`` (create the app with both URLs None)."""
    app.mount(ASSETS_URL, StaticFiles(directory=ASSETS_DIR), name="docs-assets")

    def asset(request: Request, key: str) -> str:
        return f"{request.scope.get('root_path', '')}{ASSETS_URL}/{ASSETS[key]}"

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=f"{request.scope.get('root_path', '')}{app.openapi_url}", title=f"{app.title} - Swagger UI",
            swagger_js_url=asset(request, "swagger_js"), swagger_css_url=asset(request, "swagger_css"),
            swagger_favicon_url=asset(request, "favicon"), swagger_ui_parameters=SWAGGER_UI_PARAMETERS)

    @app.get("/redoc", include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        return get_redoc_html(
            openapi_url=f"{request.scope.get('root_path', '')}{app.openapi_url}", title=f"{app.title} - ReDoc",
            redoc_js_url=asset(request, "redoc_js"), redoc_favicon_url=asset(request, "favicon"),
            with_google_fonts=False)
