"""relight: colour reflection and relighting with the bilinear operators of Granier & Damez (2004).

The public API is flat; the README shows it. ``import relight`` loads numpy only: OCIO, numba and
colour-science are imported where a computation needs them. It changes no global state (no environment
variable, no warning filter); the ``relight`` command keeps colour-science's notes about optional
packages out of its own output (see :func:`relight.cli.main`).
"""

from .coefficients import Coefficients, coefficients
from .engine import plan_relight, relight
from .illuminants import names as illuminants
from .methods import get as get_method
from .methods import methods
from .operators import (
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
from .spaces import spaces, working_space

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
    "illuminants",
    "methods",
    "multiplication_matrix",
    "multiply",
    "plan_relight",
    "relight",
    "spaces",
    "working_space",
]
