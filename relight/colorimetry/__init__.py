"""Colour spaces and lights: what the maths is applied in and to.

- :mod:`relight.colorimetry.spaces`: the working spaces of an OCIO config and their RGB->XYZ matrices;
- :mod:`relight.colorimetry.stated_primaries`: a config with no route to XYZ, given one space's primaries;
- :mod:`relight.colorimetry.coefficient_table`: a working space's coefficients by name (the shipped table);
- :mod:`relight.colorimetry.illuminants`: a light in any form (r,g,b, name, CCT, SPD, image map) -> RGB and SPD.
"""
