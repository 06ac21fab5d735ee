"""The speed-versus-accuracy benchmark and the stability study (``relight bench``); see docs/benchmarks.md.

:func:`benchmark` is the whole of ``relight bench``. Modules: :mod:`.data` (reflectance and light sets,
spectral ground truth), :mod:`.accuracy` (the reflection and relighting tasks), :mod:`.speed` (Mpixel/s
on a 4K image, and the libraries users would pick instead), :mod:`.stability` (failure rates per method
and condition), :mod:`.hard_lights` (method x light class x working space through the one light check),
:mod:`.chart` (the PNGs, matplotlib imported there only), :mod:`.run` (orchestration and
output files). Importing this package loads nothing heavy.
"""

from __future__ import annotations

import os


def check_output(output) -> None:
    """Refuse an output folder the benchmark cannot write into, before it runs (it takes a while)."""
    from ..errors import UsageError

    parent = os.path.dirname(os.path.abspath(output))
    if os.path.exists(output) and not os.path.isdir(output):
        raise UsageError(f"{output}: exists and is not a folder")
    if not os.path.isdir(parent):
        raise UsageError(f"output folder's parent does not exist: {parent}")


def benchmark(output, *, quick: bool = False, stability_only: bool = False, log=print) -> dict:
    """Accuracy, speed, stability and the charts, written into the folder ``output`` (created): the whole
    of ``relight bench`` (``quick``: a small image and a subset of the sets; ``stability_only``: the
    stability and hard-light studies alone, :func:`relight.bench.run.run_stability`). Returns the JSON's content.

    Raises :class:`relight.errors.UsageError` for an output that cannot be a folder, or when matplotlib
    (the ``relight[bench]`` extra) is missing.
    """
    from ..errors import UsageError

    check_output(output)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError("relight bench draws its chart with matplotlib: pip install 'relight[bench]'") from None
    from .run import run, run_stability

    return (run_stability if stability_only else run)(output, quick=quick, log=log)
