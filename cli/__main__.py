"""``python -m canonnav.cli ...`` is the ``canonnav`` console script."""

import sys

from .main import main

sys.exit(main())
