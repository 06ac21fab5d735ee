"""Working spaces, resolved through an OCIO config: a name or alias -> its RGB->XYZ matrix.

The config is the registry of colour spaces (OCIO's built-in studio config unless the caller gives
one). A working space must be scene-linear, since the reflection operators are bilinear in it.
Its matrix to CIE XYZ is read from the config through the ``aces_interchange`` role
(ACES2065-1), then taken from the ACES white to D65 with Bradford, as the config's own
``cie_xyz_d65_interchange`` does: every space's (1, 1, 1) is then the D65 white.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

BUILTIN_CONFIG = "studio-config-latest"

#: ACES2065-1 (AP0) RGB -> XYZ, SMPTE ST 2065-1:2012 (white x=0.32168, y=0.33767).
AP0_TO_XYZ = np.array(
    [
        [0.9525523959, 0.0, 0.0000936786],
        [0.3439664498, 0.7281660966, -0.0721325464],
        [0.0, 0.0, 1.0088251844],
    ]
)
#: Bradford cone response matrix (Lam 1985), as used by the ACES and OCIO configs.
BRADFORD = np.array([[0.8951, 0.2664, -0.1614], [-0.7502, 1.7135, 0.0367], [0.0389, -0.0685, 1.0296]])
XYZ_D65 = np.array([0.3127 / 0.3290, 1.0, (1 - 0.3127 - 0.3290) / 0.3290])


def bradford(xyz_from: np.ndarray, xyz_to: np.ndarray) -> np.ndarray:
    """The von Kries adaptation matrix in Bradford cone space from one white to another."""
    gain = (BRADFORD @ xyz_to) / (BRADFORD @ xyz_from)
    return np.linalg.inv(BRADFORD) @ np.diag(gain) @ BRADFORD


AP0_TO_XYZ_D65 = bradford(AP0_TO_XYZ @ np.ones(3), XYZ_D65) @ AP0_TO_XYZ


@dataclass(frozen=True, eq=False)
class WorkingSpace:
    """A scene-linear colour space of a config, with its matrix to D65-adapted CIE XYZ."""

    name: str
    aliases: tuple[str, ...]
    rgb_to_xyz: np.ndarray
    config_name: str

    @property
    def xyz_to_rgb(self) -> np.ndarray:
        return np.linalg.inv(self.rgb_to_xyz)


def load_config(config=None):
    """An OCIO config: ``None`` for the built-in studio config, a file path, or a ``Config``."""
    import PyOpenColorIO as ocio

    if config is None:
        return _builtin_config()
    if isinstance(config, ocio.Config):
        return config
    path = os.fspath(config)
    if not os.path.isfile(path):
        raise ValueError(f"OCIO config not found: {path}")
    try:
        return ocio.Config.CreateFromFile(path)
    except ocio.Exception as exc:
        raise ValueError(f"cannot read OCIO config {path}: {exc}") from None


@functools.lru_cache(maxsize=1)
def _builtin_config():
    import PyOpenColorIO as ocio

    return ocio.Config.CreateFromBuiltinConfig(BUILTIN_CONFIG)


def config_name(config) -> str:
    return getattr(config, "_relight_name", None) or (config.getName() or "unnamed config")


def _matrix(config, src: str, dst: str) -> np.ndarray:
    """The 3x3 matrix OCIO applies from ``src`` to ``dst``, in double precision.

    The processor's own ops are read back (``createGroupTransform``) and multiplied in float64, so the
    matrix is exact to the digits the config holds; a chain that is not only matrices is probed through
    the CPU processor (float32, about 1e-7) and checked to be linear.
    """
    exact = _exact_matrix(config.getProcessor(src, dst))
    if exact is not None:
        return exact
    cpu = config.getProcessor(src, dst).getDefaultCPUProcessor()
    probe = np.vstack([np.eye(3), [[0.18, 0.5, 2.0], [4.0, 0.03, 0.7]]]).astype(np.float32)
    mapped = np.array([cpu.applyRGB(list(map(float, v))) for v in probe])
    m = mapped[:3].T.astype(np.float64)
    if not np.allclose(mapped[3:], probe[3:] @ m.T, rtol=1e-4, atol=1e-6):
        raise ValueError(f"{src!r} -> {dst!r} is not a linear transform")
    return m


def _exact_matrix(processor) -> np.ndarray | None:
    """The product of a processor's ops when every op is a matrix without offset, else None."""
    m = np.eye(4)
    for t in processor.createGroupTransform():
        step = _matrix_op(t)
        if step is None:
            return None
        m = step @ m
    return m[:3, :3].copy()


def _matrix_op(t) -> np.ndarray | None:
    """An op's 4x4 matrix (its direction applied) when it is a MatrixTransform without offset, else None."""
    import PyOpenColorIO as ocio

    if not isinstance(t, ocio.MatrixTransform) or any(t.getOffset()):
        return None
    step = np.array(t.getMatrix(), dtype=np.float64).reshape(4, 4)
    return np.linalg.inv(step) if t.getDirection() == ocio.TRANSFORM_DIR_INVERSE else step


def is_scene_linear(cs) -> bool:
    return cs.getEncoding() == "scene-linear" and not cs.isData()


def spaces(config=None) -> list[str]:
    """Names of the config's scene-linear colour spaces, the ones usable as working spaces."""
    cfg = load_config(config)
    return [cs.getName() for cs in cfg.getColorSpaces() if is_scene_linear(cs)]


def working_space(name: str, config=None) -> WorkingSpace:
    """Resolve ``name`` (a colour space name or alias of the config) to a :class:`WorkingSpace`.

    A space that is not scene-linear is refused, with the list of the linear ones; when it is a
    per-channel curve over a linear gamut (:func:`linearisation`), the message also names the config's
    scene-linear space of that gamut, to relight in with the encoded space as the input space.
    """
    cfg = load_config(config)
    cs = cfg.getColorSpace(str(name))
    if cs is None or not is_scene_linear(cs):
        linear = ", ".join(spaces(cfg))
        what = "not a scene-linear colour space" if cs is not None else "unknown colour space"
        hint = _linear_counterpart_hint(cfg, cs) if cs is not None else ""
        raise ValueError(f"{what} {name!r}{hint}; working spaces of this config: {linear}")
    return WorkingSpace(cs.getName(), tuple(cs.getAliases()), _to_xyz_d65(cfg, cs.getName()), config_name(cfg))


def _linear_counterpart_hint(cfg, cs) -> str:
    """': a log curve over the primaries of <linear>; use ...' for a curve + matrix space, else ''."""
    found = linearisation(cs.getName(), cfg)
    if found is None:
        return ""
    counterpart = linear_counterpart(found[1], cfg)
    if counterpart is None:
        return ""
    kind = f"{cs.getEncoding()} curve" if cs.getEncoding() else "per-channel curve"
    return (
        f": a {kind} over the primaries of {counterpart!r}; relight in that space with this one as the "
        f"input: --space {counterpart!r} --input-space {cs.getName()!r} (space=, input_space= in Python)"
    )


def linear_counterpart(rgb_to_xyz: np.ndarray, config=None, atol: float = 1e-9) -> str | None:
    """The first scene-linear space of the config whose RGB -> XYZ (D65) matrix is ``rgb_to_xyz``."""
    cfg = load_config(config)
    for name in spaces(cfg):
        try:
            m = _to_xyz_d65(cfg, name)
        except ValueError:
            continue
        if np.allclose(m, rgb_to_xyz, rtol=0, atol=atol):
            return name
    return None


def linearisation(name: str, config=None):
    """``(curve_processor, rgb_to_xyz)`` for a colour space that is per-channel curves, then matrices.

    The space's conversion to the scene reference is read op by op (``createGroupTransform``): a
    leading run of per-channel curves (log, exponent, 1D LUT, range, CDL without saturation, ...)
    followed by offset-free matrices. ``curve_processor`` is OCIO's CPU processor of the curves alone:
    encoded values -> linear values in the space's own primaries. ``rgb_to_xyz`` is the float64 product
    of the matrices, taken to D65 XYZ as the working spaces' are. ``None`` for any other chain (a 3D
    LUT, matrices before curves, a clamp after them, no curve at all) and for display-referred or data
    spaces.
    """
    import PyOpenColorIO as ocio

    cfg = load_config(config)
    cs = cfg.getColorSpace(str(name))
    if cs is None or cs.isData() or cs.getReferenceSpaceType() != _scene_reference():
        return None
    dst, post = _xyz_route(cfg)
    ops = list(cfg.getProcessor(cs.getName(), dst).createGroupTransform())
    split = next((i for i, t in enumerate(ops) if isinstance(t, ocio.MatrixTransform)), len(ops))
    curves, matrices = ops[:split], ops[split:]
    if not curves or not all(_is_per_channel(t) for t in curves):
        return None
    m = np.eye(4)
    for t in matrices:
        step = _matrix_op(t)
        if step is None:
            return None
        m = step @ m
    group = ocio.GroupTransform()
    for t in curves:
        group.appendTransform(t)
    return cfg.getProcessor(group).getDefaultCPUProcessor(), post @ m[:3, :3]


def _is_per_channel(t) -> bool:
    """Whether an op acts on each channel alone (a curve), with no cross-channel term."""
    import PyOpenColorIO as ocio

    curves = (
        ocio.LogCameraTransform,
        ocio.LogAffineTransform,
        ocio.LogTransform,
        ocio.ExponentTransform,
        ocio.ExponentWithLinearTransform,
        ocio.RangeTransform,
    )
    if isinstance(t, curves):
        return True
    if isinstance(t, ocio.Lut1DTransform):
        return t.getHueAdjust() == ocio.HUE_NONE
    if isinstance(t, ocio.CDLTransform):
        return t.getSat() == 1.0
    if isinstance(t, ocio.FixedFunctionTransform):
        styles = ("FIXED_FUNCTION_LIN_TO_PQ", "FIXED_FUNCTION_LIN_TO_GAMMA_LOG", "FIXED_FUNCTION_LIN_TO_DOUBLE_LOG")
        return t.getStyle() in {getattr(ocio.FixedFunctionStyle, s, None) for s in styles} - {None}
    return False


def _to_xyz_d65(cfg, name: str) -> np.ndarray:
    """RGB -> D65 XYZ: through the ``aces_interchange`` role (ACES2065-1, then Bradford to D65), else
    the ``cie_xyz_d65_interchange`` role when it is a scene-referred space."""
    dst, post = _xyz_route(cfg)
    return post @ _matrix(cfg, name, dst)


def _xyz_route(cfg) -> tuple[str, np.ndarray]:
    """The space to reach D65 XYZ through, and the matrix from it to D65 XYZ (see :func:`_to_xyz_d65`)."""
    interchange = cfg.getRoleColorSpace("aces_interchange")
    if interchange:
        return interchange, AP0_TO_XYZ_D65
    xyz = cfg.getColorSpace(cfg.getRoleColorSpace("cie_xyz_d65_interchange") or "")
    if xyz is not None and xyz.getReferenceSpaceType() == _scene_reference():
        return xyz.getName(), np.eye(3)
    raise ValueError(
        "the OCIO config defines neither an aces_interchange role nor a scene-referred "
        "cie_xyz_d65_interchange role to reach CIE XYZ from"
    )


def _scene_reference():
    import PyOpenColorIO as ocio

    return ocio.REFERENCE_SPACE_SCENE
