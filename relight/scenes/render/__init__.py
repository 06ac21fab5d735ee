"""The renderer of the validation scenes (Granier & Damez 2004, section 7.3): moderngl on EGL.

- :mod:`relight.scenes.render.scene`: the Cornell box and the lounge as plain data (quads, materials, camera);
- :mod:`relight.scenes.render.spectra`: measured spectra, n-band integration against the CIE 1931 CMFs, ΔE00;
- :mod:`relight.scenes.render.representations`: what a radiance is stored as: RGB (classical, bilinear), point
  samples, box bands, a linear basis fitted to the scene, the 76 samples;
- :mod:`relight.scenes.render.context`: the one place that creates moderngl contexts and loads the GLSL programs;
- :mod:`relight.scenes.render.direct`: direct lighting with shadows (fig. 4) in any representation;
- :mod:`relight.scenes.render.sheet`: EXR output and the comparison sheet with ΔE00 maps.

Nothing here is imported by ``import relight``; moderngl, colour and OpenImageIO load inside functions.
"""
