"""Each package imports only the packages below it (the runtime at the bottom, the CLI front door on top),
and no module imports another module's private (``_name``) names."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# package -> the project packages it may import (directly; the front door imports the others by name, lazily)
ALLOWED = {
    "models": set(),
    "runtime": {"models"},
    "cluster": set(),  # Ray plumbing: knows nothing of what it runs
    "dataset": {"runtime", "models"},
    "export": {"runtime", "models", "dataset"},
    "training": {"runtime", "models", "dataset", "export", "cluster"},
    "ros": {"runtime", "models"},  # robots' messages around the runtime
    "sim": {"runtime", "models", "dataset", "cluster", "ros"},
    "server": {"runtime", "models"},
    "cli": {"runtime"},
}


def _imports(package: str):
    """(file, imported canonnav package, imported names) of every absolute or relative project import."""
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                if node.level:  # relative: inside the same package
                    yield path, package, [a.name for a in node.names], node.module or ""
                elif node.module and node.module.startswith("canonnav."):
                    yield path, node.module.split(".")[1], [a.name for a in node.names], node.module
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("canonnav."):
                        yield path, alias.name.split(".")[1], [], alias.name


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_those_below(package: str) -> None:
    bad = sorted({f"{p.relative_to(ROOT)} imports canonnav.{dep}" for p, dep, _, _ in _imports(package)
                  if dep != package and dep not in ALLOWED[package]})
    assert not bad, bad


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_private_name_crosses_a_module(package: str) -> None:
    bad = sorted({f"{p.relative_to(ROOT)}: {name} from {module or '.'}" for p, _, names, module in _imports(package)
                  for name in names if name.startswith("_") and not name.startswith("__")})
    assert not bad, bad
