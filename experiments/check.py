"""Bookkeeping of the experiments, run on demand (not part of the test suite): the committed result files say
what the notes and the shipped model's provenance say, and the experiment scripts' own logic holds on
hand-worked cases. A change to the simulator or a model can break these without anything being wrong in the
product: then rerun the experiment, or record why its figures moved.

    python experiments/check.py [pytest args]     # needs the sim extra (and the export extra for nothing here)
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    raise SystemExit(pytest.main(["-q", "-p", "no:cacheprovider", "--rootdir", str(here), str(here / "tests"),
                                  *sys.argv[1:]]))
