"""Make ``canonnav.sim`` importable before the editable install maps it (a fresh ``pip install -e .`` does).

The package is loaded under its real name from ``sim/``, so its relative imports resolve inside
``canonnav.sim`` and no module is loaded twice.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

try:
    import canonnav.sim  # noqa: F401
except ModuleNotFoundError:
    import canonnav

    _dir = Path(__file__).resolve().parents[2] / "sim"
    _spec = importlib.util.spec_from_file_location("canonnav.sim", _dir / "__init__.py",
                                                   submodule_search_locations=[str(_dir)])
    _module = importlib.util.module_from_spec(_spec)
    sys.modules["canonnav.sim"] = _module
    _spec.loader.exec_module(_module)
    canonnav.sim = _module
