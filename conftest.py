"""Settings for every test run (tests/, server/tests/ and the doctests in relight/)."""

import os

# The suite checks relight against its default config, the built-in studio config that relight uses when
# $OCIO is unset; a workstation's $OCIO (a studio or Blender config) must not change what it checks. The
# tests of $OCIO itself set it for their own processes (tests/test_ocio_pipeline.py).
os.environ.pop("OCIO", None)
