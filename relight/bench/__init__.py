"""The speed-versus-accuracy benchmark and the stability study (``relight bench``); see docs/benchmarks.md.

Modules: :mod:`.data` (reflectance and light sets, spectral ground truth), :mod:`.accuracy` (the reflection
and relighting tasks), :mod:`.speed` (Mpixel/s on a 4K image, and the libraries users would pick
instead), :mod:`.stability` (failure rates per method and condition), :mod:`.chart` (the PNGs, matplotlib
imported there only), :mod:`.run` (orchestration and output files), :mod:`.commands` (the CLI parser).
"""
