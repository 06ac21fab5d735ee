"""A file's colour space found in an OCIO config by its primaries, when the config does not know its name.

A header declares its space by a name (``colorInteropID``, ``oiio:ColorSpace``), by EXR ``chromaticities``,
or not at all (OpenEXR's default: Rec.709 primaries, D65 white). A config may name the same RGB otherwise
(Blender's ``Linear``, an ACES 1.0.3 config's ``ACES - ACES2065-1``). :func:`match_space` compares the
file's RGB -> D65 XYZ matrix with that of each scene-linear space of the config
(:func:`relight.colorimetry.spaces.to_xyz_d65`, the config's own chain) and takes the nearest within
:data:`MATRIX_TOLERANCE`; when none is that close it names the nearest ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MATRIX_TOLERANCE", "Match", "match_space", "reference_matrix"]

#: The largest difference allowed in any element of the two RGB -> XYZ matrices. Chromaticities written
#: to 4 decimals (0.3127, 0.3290) and the configs' exact ones differ by about 1e-4 in the matrix; two
#: different gamuts (Rec.709 and P3-D65) by 0.08 or more.
MATRIX_TOLERANCE = 2e-3
_NEAREST = 3  # spaces named when none matches

_MATRICES: dict[int, tuple] = {}  # id(config) -> (config, {name: matrix}); configs are cached and read-only


def _linear_matrices(config) -> dict:
    from relight.colorimetry.spaces import spaces, to_xyz_d65

    held = _MATRICES.get(id(config))
    if held is not None and held[0] is config:
        return held[1]
    found = {}
    for name in spaces(config, include_inactive=True):
        try:
            found[name] = to_xyz_d65(config, name)
        except Exception:  # a space with no route to XYZ (or a missing LUT) cannot match
            continue
    _MATRICES[id(config)] = (config, found)
    while len(_MATRICES) > 8:
        _MATRICES.pop(next(iter(_MATRICES)))
    return found


@dataclass(frozen=True)
class Match:
    """The config's space for a file's RGB, or None, with the nearest spaces and their distances."""

    name: str | None
    distance: float
    nearest: tuple[tuple[str, float], ...]

    def nearest_text(self) -> str:
        if not self.nearest:
            return "it has no scene-linear space with a route to CIE XYZ"
        return "nearest: " + ", ".join(f"{name!r} ({d:.3g})" for name, d in self.nearest)


def match_space(rgb_to_xyz: np.ndarray, config, tolerance: float = MATRIX_TOLERANCE) -> Match:
    """The scene-linear space of ``config`` whose RGB -> D65 XYZ matrix is nearest ``rgb_to_xyz`` (largest
    element difference), if it is within ``tolerance``."""
    target = np.asarray(rgb_to_xyz, dtype=np.float64)
    ranked = sorted(
        ((name, float(np.max(np.abs(m - target)))) for name, m in _linear_matrices(config).items()),
        key=lambda item: item[1],
    )
    best = ranked[0] if ranked and ranked[0][1] <= tolerance else None
    return Match(best[0] if best else None, best[1] if best else float("inf"), tuple(ranked[:_NEAREST]))


def reference_matrix(name: str) -> np.ndarray | None:
    """RGB -> D65 XYZ of a space that OCIO's built-in studio config names (or aliases) ``name``, e.g. an
    interop ID ``lin_rec709_scene``; None when it does not know it or it is not scene-linear."""
    from relight.colorimetry.spaces import BUILTIN_CONFIG, URI_SCHEME, is_scene_linear, load_config, to_xyz_d65

    studio = load_config(URI_SCHEME + BUILTIN_CONFIG)
    cs = studio.getColorSpace(str(name))
    if cs is None or not is_scene_linear(cs, studio):
        return None
    try:
        return to_xyz_d65(studio, cs.getName())
    except Exception:  # a route OCIO cannot build
        return None
