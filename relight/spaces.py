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
    import PyOpenColorIO as ocio

    m = np.eye(4)
    for t in processor.createGroupTransform():
        if not isinstance(t, ocio.MatrixTransform) or any(t.getOffset()):
            return None
        step = np.array(t.getMatrix(), dtype=np.float64).reshape(4, 4)
        m = (np.linalg.inv(step) if t.getDirection() == ocio.TRANSFORM_DIR_INVERSE else step) @ m
    return m[:3, :3].copy()


def is_scene_linear(cs) -> bool:
    return cs.getEncoding() == "scene-linear" and not cs.isData()


def spaces(config=None) -> list[str]:
    """Names of the config's scene-linear colour spaces, the ones usable as working spaces."""
    cfg = load_config(config)
    return [cs.getName() for cs in cfg.getColorSpaces() if is_scene_linear(cs)]


def working_space(name: str, config=None) -> WorkingSpace:
    """Resolve ``name`` (a colour space name or alias of the config) to a :class:`WorkingSpace`."""
    cfg = load_config(config)
    cs = cfg.getColorSpace(str(name))
    if cs is None or not is_scene_linear(cs):
        linear = ", ".join(spaces(cfg))
        what = "not a scene-linear colour space" if cs is not None else "unknown colour space"
        raise ValueError(f"{what} {name!r}; working spaces of this config: {linear}")
    return WorkingSpace(cs.getName(), tuple(cs.getAliases()), _to_xyz_d65(cfg, cs.getName()), config_name(cfg))


def _to_xyz_d65(cfg, name: str) -> np.ndarray:
    """RGB -> D65 XYZ: through the ``aces_interchange`` role (ACES2065-1, then Bradford to D65), else
    the ``cie_xyz_d65_interchange`` role when it is a scene-referred space."""
    interchange = cfg.getRoleColorSpace("aces_interchange")
    if interchange:
        return AP0_TO_XYZ_D65 @ _matrix(cfg, name, interchange)
    xyz = cfg.getColorSpace(cfg.getRoleColorSpace("cie_xyz_d65_interchange") or "")
    if xyz is not None and xyz.getReferenceSpaceType() == _scene_reference():
        return _matrix(cfg, name, xyz.getName())
    raise ValueError(
        "the OCIO config defines neither an aces_interchange role nor a scene-referred "
        "cie_xyz_d65_interchange role to reach CIE XYZ from"
    )


def _scene_reference():
    import PyOpenColorIO as ocio

    return ocio.REFERENCE_SPACE_SCENE
