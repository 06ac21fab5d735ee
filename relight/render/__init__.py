"""Validation scenes for the bilinear reflection model (Granier & Damez 2004, sections 7.1 and 7.3).

- :func:`render` and :func:`radiosity` (from :mod:`relight.render.figures`): the paper's figures 4 and
  5 as plain functions, what ``relight render`` and ``relight radiosity`` run;
- :mod:`relight.render.scene`: the Cornell box and the lounge as plain data (quads, materials, camera);
- :mod:`relight.render.spectra`: measured spectra, n-band integration against the CIE 1931 CMFs, ΔE00;
- :mod:`relight.render.representations`: what a radiance is stored as: RGB (classical, bilinear), point
  samples, box bands, a linear basis fitted to the scene, the 76 samples;
- :mod:`relight.render.chooser`: the cheapest representation whose estimated ΔE00 meets a tolerance;
- :mod:`relight.render.context`: the one place that creates moderngl contexts and loads the GLSL programs;
- :mod:`relight.render.direct`: direct lighting with shadows (fig. 4) in any representation;
- :mod:`relight.render.sheet`: EXR output and the comparison sheet with ΔE00 maps.

Nothing here is imported by ``import relight``; moderngl, colour and OpenImageIO load inside functions.
"""

from .figures import radiosity, render

__all__ = ["radiosity", "render"]
