"""relight: colour reflection and relighting with the bilinear operators of Granier & Damez (2004).

The public API is flat; the README shows it. ``import relight`` loads numpy only: OCIO, numba and
colour-science are imported where a computation needs them. It changes no global state (no environment
variable, no warning filter); the ``relight`` command keeps colour-science's notes about optional
packages out of its own output (see :func:`relight.cli.main`).
"""

from relight.colorimetry.coefficient_table import coefficients
from relight.colorimetry.illuminants import names as list_illuminants
from relight.colorimetry.spaces import spaces as list_spaces
from relight.colorimetry.spaces import working_space
from relight.engine import plan_relight, relight
from relight.maths.coefficients import Coefficients
from relight.maths.operators import (
    DEFAULT_THRESHOLD,
    IllConditionedWarning,
    apply_matrix,
    conditioning,
    divide,
    divide_multiply,
    division_matrix,
    multiplication_matrix,
    multiply,
)
from relight.methods import get as get_method
from relight.methods import methods as list_methods

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_THRESHOLD",
    "Coefficients",
    "IllConditionedWarning",
    "apply_matrix",
    "coefficients",
    "conditioning",
    "divide",
    "divide_multiply",
    "division_matrix",
    "get_method",
    "list_illuminants",
    "list_methods",
    "list_spaces",
    "multiplication_matrix",
    "multiply",
    "plan_relight",
    "relight",
    "working_space",
]
