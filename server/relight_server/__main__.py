"""``python -m relight_server [--host H] [--port P] [limit flags]``: the same as ``relight-server``."""

import sys

from .cli import main

sys.exit(main())
