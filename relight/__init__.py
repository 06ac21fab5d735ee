"""relight: colour reflection and relighting with the bilinear operators of Granier & Damez (2004).

The public API is flat; the README shows it. ``import relight`` loads numpy only: OCIO, numba and
colour-science are imported where a computation needs them.
"""

import os

# colour-science warns at import about optional packages relight does not use (matplotlib for its
# plots); a user who wants the warnings back sets the variable to False.
os.environ.setdefault("COLOUR_SCIENCE__FILTER_USAGE_WARNINGS", "True")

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
