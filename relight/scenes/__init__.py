"""Validation scenes: classical vs bilinear vs spectral reflection (Granier & Damez 2004, section 7).

- :mod:`relight.scenes.render`: the moderngl renderer (EGL) and what the scenes are made of;
- :mod:`relight.scenes.radiosity`: progressive radiosity over the same scenes and representations;
- :mod:`relight.scenes.chooser`: the cheapest representation whose estimated ΔE00 meets a tolerance (from a
  coarse solve of either);
- :mod:`relight.scenes.figures`: the paper's figures 4 and 5 as plain functions (``figures.render``,
  ``figures.radiosity``), what ``relight render`` and ``relight radiosity`` run.

The contract in pyproject.toml keeps the order: figures > chooser > radiosity > render.
"""
