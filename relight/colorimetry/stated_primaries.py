"""A config's missing route to CIE XYZ, stated by the user: one space's primaries or RGB->XYZ matrix.

A config such as spi-vfx's names its spaces (``lnf``, ``lg10``) but never says what their primaries are,
so no working space of it has a matrix to XYZ (:func:`relight.colorimetry.spaces.route_for` refuses). Stating one
linear space's primaries (``--primaries 'lnf=ITU-R BT.709'``) is enough: :func:`with_stated_primaries`
returns a copy of the config with a colour space ``CIE XYZ-D65 - stated`` (that space followed by the
stated matrix) and the ``cie_xyz_d65_interchange`` role on it, so every other space reaches XYZ through
OCIO's own processor to it, and an exported config carries the statement for every tool.

A statement is ``SPACE=VALUE``, the value one of: a colour-science RGB colourspace name (``ITU-R
BT.709``, ``sRGB``, ``ACEScg``, ``lin_rec709_scene``...), six or eight numbers ``xr,yr,xg,yg,xb,yb[,xw,yw]``
(the white defaults to D65), or the nine numbers of the RGB->XYZ matrix (row by row, D65-adapted). A
white other than D65 is adapted to D65 with Bradford, as the ACES configs do.
"""

from __future__ import annotations

import copy

import numpy as np

from relight.errors import UnknownName, UsageError

STATED_SPACE = "CIE XYZ-D65 - stated"
FORMS = "a colour-science colourspace name, xr,yr,xg,yg,xb,yb[,xw,yw], or 9 numbers (the RGB->XYZ matrix)"


def parse_statement(statement) -> tuple[str, np.ndarray, str]:
    """``(space, rgb_to_xyz_d65, text)`` from ``'SPACE=VALUE'`` or a ``(space, value)`` pair."""
    if isinstance(statement, str):
        space, sep, value = statement.partition("=")
        if not sep or not space.strip() or not value.strip():
            raise UsageError(f"--primaries takes SPACE=PRIMARIES ({FORMS}), got {statement!r}")
    else:
        try:
            space, value = statement
        except (TypeError, ValueError):
            raise UsageError(f"primaries= takes 'SPACE=PRIMARIES' or (space, primaries), got {statement!r}") from None
    text = value if isinstance(value, str) else ",".join(f"{float(v):.10g}" for v in np.ravel(value))
    return str(space).strip(), rgb_to_xyz_of(value), f"{str(space).strip()}={text.strip()}"


def rgb_to_xyz_of(value) -> np.ndarray:
    """The D65-adapted RGB->XYZ matrix a primaries statement's value means (see the module doc)."""
    import colour

    from relight.colorimetry.spaces import XYZ_D65, bradford

    numbers = _numbers(value)
    if numbers is None:
        try:
            cs = colour.RGB_COLOURSPACES[str(value).strip()]
        except KeyError:
            raise UnknownName(f"unknown primaries {value!r}: give {FORMS}") from None
        primaries, white = np.asarray(cs.primaries, float), np.asarray(cs.whitepoint, float)
    elif numbers.size == 9:
        m = numbers.reshape(3, 3)
        if not np.isfinite(m).all() or abs(np.linalg.det(m)) < 1e-12:
            raise UsageError(f"the stated RGB->XYZ matrix {value!r} is not invertible")
        return m
    elif numbers.size in (6, 8):
        primaries = numbers[:6].reshape(3, 2)
        white = numbers[6:] if numbers.size == 8 else colour.XYZ_to_xy(XYZ_D65)
    else:
        raise UsageError(f"primaries take 6, 8 or 9 numbers, got {numbers.size}: {FORMS}")
    try:
        npm = colour.normalised_primary_matrix(primaries, white)
    except Exception as exc:  # degenerate primaries: a singular matrix
        raise UsageError(f"primaries {value!r} do not make an RGB space: {exc}") from None
    if not np.isfinite(npm).all():
        raise UsageError(f"primaries {value!r} do not make an RGB space")
    return bradford(colour.xy_to_XYZ(white), XYZ_D65) @ npm


def _numbers(value) -> np.ndarray | None:
    if not isinstance(value, str):
        return np.asarray(value, dtype=float).ravel()
    parts = value.replace(";", ",").split(",")
    try:
        return np.array([float(p) for p in parts], dtype=float) if len(parts) > 1 else None
    except ValueError:
        return None


def with_stated_primaries(config, statement):
    """A copy of ``config`` whose ``cie_xyz_d65_interchange`` role is the XYZ the statement defines.

    Refused when the space is unknown or not scene-linear, or when the config already reaches XYZ from
    it (the statement would contradict the config).
    """
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import config_name, is_scene_linear, load_config, route_for

    cfg = load_config(config)
    space, m, text = parse_statement(statement)
    cs = cfg.getColorSpace(space)
    if cs is None or not is_scene_linear(cs, cfg):
        what = "unknown colour space" if cs is None else "not a scene-linear colour space"
        raise UnknownName(f"--primaries {text!r}: {what} {space!r} in {config_name(cfg)}")
    try:
        route, _ = route_for(cfg, cs.getName())
    except UsageError:
        route = None
    if route is not None:
        raise UsageError(
            f"--primaries {text!r}: {config_name(cfg)} already reaches CIE XYZ from {cs.getName()!r} "
            f"through its {route.how}; --primaries is for a config without such a route"
        )
    out = copy.deepcopy(cfg)
    xyz = ocio.ColorSpace(ocio.REFERENCE_SPACE_SCENE, STATED_SPACE, family="Utility")
    xyz.setDescription(f"CIE XYZ (D65-adapted) reached from {cs.getName()} by --primaries {text} (relight)")
    if cfg.getMajorVersion() >= 2:
        xyz.setEncoding("scene-linear")
    xyz.setTransform(_from_reference(cs, m), ocio.COLORSPACE_DIR_FROM_REFERENCE)
    out.addColorSpace(xyz)
    out.setRole("cie_xyz_d65_interchange", STATED_SPACE)
    return out


def _from_reference(cs, m: np.ndarray):
    """reference -> ``cs`` (its own transform, or the inverse of its to-reference one) -> XYZ by ``m``."""
    import PyOpenColorIO as ocio

    group = ocio.GroupTransform()
    from_ref = cs.getTransform(ocio.COLORSPACE_DIR_FROM_REFERENCE)
    to_ref = cs.getTransform(ocio.COLORSPACE_DIR_TO_REFERENCE)
    if from_ref is not None:
        group.appendTransform(copy.deepcopy(from_ref))
    elif to_ref is not None:
        inverse = copy.deepcopy(to_ref)
        forward = inverse.getDirection() == ocio.TRANSFORM_DIR_FORWARD
        inverse.setDirection(ocio.TRANSFORM_DIR_INVERSE if forward else ocio.TRANSFORM_DIR_FORWARD)
        group.appendTransform(inverse)
    m44 = np.eye(4)
    m44[:3, :3] = m
    group.appendTransform(ocio.MatrixTransform(matrix=[float(v) for v in m44.ravel()]))
    return group
