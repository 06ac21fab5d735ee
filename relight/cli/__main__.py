"""``python -m relight.cli``: the same as the ``relight`` command."""

import sys

from . import main

sys.exit(main())
