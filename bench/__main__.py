"""``python -m bench``: the performance benchmark (see bench/performance.py)."""

import sys

from .performance import main

sys.exit(main())
