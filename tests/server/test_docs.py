"""Documentation that works offline and cannot drift: ``/docs`` and ``/redoc`` load only the app's own assets,
and docs/server.md documents every setting, endpoint and ``serve`` flag the code has."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from canonnav.server import cli
from canonnav.server.app import create_app
from canonnav.server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
SERVER_MD = ROOT / "docs" / "server.md"
URL_ATTRS = re.compile(r"""(?:src|href|spec-url)\s*=\s*["']([^"']+)["']|\burl:\s*'([^']+)'""")


def page_urls(html: str) -> list[str]:
    return [a or b for a, b in URL_ATTRS.findall(html)]


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_doc_pages_load_only_local_assets(client: TestClient, page: str) -> None:
    r = client.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "http://" not in r.text and "https://" not in r.text, r.text  # no CDN, no web fonts
    urls = page_urls(r.text)
    assert "/openapi.json" in urls and len(urls) >= 3, urls  # the schema, the script, the favicon (and CSS)
    for url in urls:
        assert url.startswith("/"), url
        asset = client.get(url)
        assert asset.status_code == 200, url
        assert len(asset.content) > 1000, (url, len(asset.content))  # the real bundles, not an error page


def test_swagger_ui_is_the_openapi_31_capable_bundle(client: TestClient) -> None:
    """FastAPI emits OpenAPI 3.1, which Swagger UI renders from version 5 on (4.x shows an error)."""
    assert client.get("/openapi.json").json()["openapi"].startswith("3.1")
    html = client.get("/docs").text
    js = next(u for u in page_urls(html) if u.endswith(".js"))
    assert re.search(r'"5\.\d+\.\d+"', client.get(js).text), "the Swagger UI bundle is not version 5"


def test_doc_pages_need_the_token_when_set(default_planner) -> None:
    with TestClient(create_app(Settings(api_token="s3cret"), planner=default_planner)) as c:
        assert c.get("/docs").status_code == 401
        assert c.get("/docs-assets/swagger-ui-bundle.js").status_code == 401
        good = {"Authorization": "Bearer s3cret"}
        assert c.get("/docs", headers=good).status_code == 200
        assert c.get("/docs-assets/swagger-ui-bundle.js", headers=good).status_code == 200


def settings_table(text: str) -> dict[str, tuple[str, str]]:
    """A settings table in markdown: variable -> (default, meaning)."""
    rows = re.findall(r"^\| `(CANONNAV_[A-Z0-9_]+)` \| ([^|]+) \| (.+) \|$", text, re.M)
    return {name: (default.strip(), meaning.strip()) for name, default, meaning in rows}


@pytest.mark.parametrize("doc", ["docs/server.md"])
def test_settings_tables_list_every_setting(doc: str) -> None:
    table = settings_table((ROOT / doc).read_text())
    fields = {f"CANONNAV_{name.upper()}": info for name, info in Settings.model_fields.items()}
    assert set(table) == set(fields), (set(fields) - set(table), set(table) - set(fields))
    for name, info in fields.items():  # literal defaults appear as written in the table's default column
        default = info.default
        if isinstance(default, bool):
            assert table[name][0] == f"`{str(default).lower()}`", name
        elif isinstance(default, int | float | str):
            assert table[name][0] == f"`{default}`", (name, table[name][0], default)


def test_server_md_documents_every_route_and_flag(client: TestClient) -> None:
    text = SERVER_MD.read_text()
    paths = {getattr(r, "path", None) for r in client.app.routes} - {None}
    for path in paths:
        assert f"`{path}`" in text or f"`GET {path}`" in text or f"`POST {path}`" in text, path
    help_text = cli.build_parser(argparse.ArgumentParser(prog="canonnav serve")).format_help()
    flags = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", help_text)) - {"--help"}
    assert {"--model", "--host", "--port", "--max-queue", "--verbose"} <= flags, flags
    for flag in flags:
        assert f"`{flag}" in text, flag


def test_install_commands_work_from_a_clone() -> None:
    """The package is not on an index: nothing tells users to install ``canonnav-edge[...]`` by name."""
    sources = [SERVER_MD, *sorted((ROOT / "server").glob("*.py"))]
    readme = (ROOT / "README.md").read_text()
    http = readme[readme.index("## Serve it over HTTP"):readme.index("\n## ", readme.index("## Serve it over HTTP"))]
    for name, text in [(str(p), p.read_text()) for p in sources] + [("README HTTP section", http)]:
        assert "canonnav-edge[" not in text, name
    assert "pip install '.[server]'" in cli.SERVER_HINT
    assert 'pip install ".[server]"' in http and 'pip install ".[server]"' in SERVER_MD.read_text()


def test_server_md_names_every_module_of_the_package() -> None:
    """The module list at the top of docs/server.md names each file of server/, and nothing that is not there."""
    intro = SERVER_MD.read_text().split("\n\n")[1]
    named = set(re.findall(r"`([a-z_]+\.py)`", intro))
    actual = {p.name for p in (ROOT / "server").glob("*.py")} - {"__init__.py"}
    assert named == actual, (actual - named, named - actual)


def test_ini_blocks_have_no_trailing_comments() -> None:
    """systemd takes everything after `=` as the value: a comment must be a line of its own."""
    blocks = re.findall(r"```ini\n(.*?)```", SERVER_MD.read_text(), re.S)
    assert blocks
    for line in (line.strip() for block in blocks for line in block.splitlines()):
        assert line.startswith(("#", "[")) or not line or "#" not in line, line
