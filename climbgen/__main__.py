"""``python -m climbgen ARGS``: the same as the ``climbgen`` console script."""

import sys

from .cli import main

sys.exit(main())
