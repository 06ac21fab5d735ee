"""Progressive-refinement radiosity (Cohen et al. 1988) in any representation of
:mod:`relight.scenes.render.representations`: classical, bilinear, samples, bands, a linear basis, the 76
samples (Granier & Damez 2004, section 7.1, figs. 5 and 6).

- :mod:`~relight.scenes.radiosity.geometry`: patches, meshing, sample points, shadow rays (numpy);
- :mod:`~relight.scenes.radiosity.formfactors`: analytic point-to-polygon form factors with ray-cast visibility;
- :mod:`~relight.scenes.radiosity.subdivision`: adaptive meshing where the direct light varies;
- :mod:`~relight.scenes.radiosity.hemicube`: hemicube form factors rendered with moderngl (the cross-check);
- :mod:`~relight.scenes.radiosity.solve`: the shooting solver (it stops on the total unshot power) and the energy
  balance of what was shot;
- :mod:`~relight.scenes.radiosity.study`: the comparisons against the spectral solution reported in docs/validation.md.
"""
