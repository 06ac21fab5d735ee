"""The paper's maths, on arrays only (numpy and numba; no colour library, no OCIO, no files).

- :mod:`relight.maths.coefficients`: the K tensor from CMFs (eqs. 4, 10-12), the projection onto eqs. 5 and 9,
  the presets (iso_rgb_rr5227, classical), the transfer control (section 6);
- :mod:`relight.maths.operators`: ⊗ and ⊘ on (..., 3) arrays, constant-operand matrices (section 4.3),
  conditioning and the regularisation policy of ⊘;
- :mod:`relight.maths.kernels`: the numba loops behind the operators.
"""
