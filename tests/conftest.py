import numpy as np
import pytest

import relight


@pytest.fixture(scope="session")
def rec709():
    """Coefficients computed for lin_rec709 (CIE 1931 2°, D65): the project's default."""
    return relight.coefficients("lin_rec709")


@pytest.fixture(scope="session")
def paper():
    return relight.coefficients("iso_rgb_rr5227")


@pytest.fixture(params=["rec709", "paper"])
def K(request, rec709, paper):
    return {"rec709": rec709, "paper": paper}[request.param]


@pytest.fixture
def rng():
    return np.random.default_rng(20041)
