"""Working spaces, resolved through an OCIO config: a name or alias -> its RGB->XYZ (D65) matrix.

The config is the registry of colour spaces: ``$OCIO`` when it is set, else OCIO's built-in studio
config; or a file, an ``.ocioz`` archive or an ``ocio://`` URI the caller gives (:func:`load_config`).
A working space must be scene-linear, since the reflection operators are bilinear in it; OCIO says which
spaces are (:func:`is_scene_linear`: the ``encoding`` when the config has one, else the ``scene_linear``
role, else ``Config.isColorSpaceLinear``), so configs without ``encoding:`` (every v1 config,
Blender's) have working spaces too.

The matrix to CIE XYZ is the one OCIO itself builds (:func:`to_xyz_d65`): the processor from the space to
the config's ``cie_xyz_d65_interchange`` space (scene-referred, or display-referred through the default
view transform when that is a matrix), else to its ``aces_interchange`` space followed by ACES2065-1 ->
D65 XYZ with Bradford, as the ACES configs do; each space's chain (built-in transforms, FileTransforms on
``.spimtx`` files) is the config's own, so a camera gamut gets the adaptation the config uses. A config
with no such route (spi-vfx style) is refused with the way forward: state one space's primaries
(:mod:`relight.colorimetry.stated_primaries`, ``--primaries``).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

from relight.errors import UnknownName, UsageError

BUILTIN_CONFIG = "studio-config-latest"
URI_SCHEME = "ocio://"
#: The roles the XYZ route goes through, in the order they are tried.
XYZ_ROLE, ACES_ROLE = "cie_xyz_d65_interchange", "aces_interchange"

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


# --- the config -------------------------------------------------------------------------------------


def default_config() -> str:
    """What ``config=None`` means: ``$OCIO`` when it is set (a file, an archive or a URI), as in every
    OCIO tool, else ``ocio://studio-config-latest``."""
    return os.environ.get("OCIO") or URI_SCHEME + BUILTIN_CONFIG


def load_config(config=None):
    """An OCIO config: ``None`` (:func:`default_config`), a ``Config``, a file, an ``.ocioz`` or an
    ``ocio://`` URI. Loaded configs are cached (files by path, size and time); treat them as read-only.

    Raises :class:`~relight.errors.UnknownName` for a file or built-in config that does not exist and
    :class:`~relight.errors.UsageError` for one OCIO cannot read, in one line.
    """
    import PyOpenColorIO as ocio

    if isinstance(config, ocio.Config):
        return config
    source = default_config() if config is None else os.fspath(config)
    origin = " (from $OCIO)" if config is None and os.environ.get("OCIO") else ""
    if not source.startswith(URI_SCHEME):
        if not os.path.isfile(source):
            raise UnknownName(f"OCIO config not found: {source}{origin}")
        stat = os.stat(source)
        return _load(os.path.abspath(source), (stat.st_mtime_ns, stat.st_size), origin)
    return _load(source, None, origin)


@functools.lru_cache(maxsize=8)
def _load(source: str, _stamp, origin: str):
    import PyOpenColorIO as ocio

    try:
        cfg = ocio.Config.CreateFromFile(source)
        _SOURCES[id(cfg)] = (cfg, source)  # for config_name of a config without a name
        while len(_SOURCES) > 32:
            _SOURCES.pop(next(iter(_SOURCES)))
        return cfg
    except ocio.Exception as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if source.startswith(URI_SCHEME):
            known = ", ".join(URI_SCHEME + n for n in ("default", "cg-config-latest", BUILTIN_CONFIG))
            raise UnknownName(f"unknown built-in OCIO config {source}{origin} ({first}); e.g. {known}") from None
        raise UsageError(f"cannot read OCIO config {source}{origin}: {first}") from None


_SOURCES: dict[int, tuple] = {}


def config_name(config) -> str:
    """The config's name, else the file or URI it was loaded from."""
    if config.getName():
        return config.getName()
    loaded = _SOURCES.get(id(config))
    return f"the OCIO config {loaded[1]}" if loaded is not None and loaded[0] is config else "an unnamed OCIO config"


# --- which spaces are working spaces -----------------------------------------------------------------


def is_scene_linear(cs, config=None) -> bool:
    """Whether ``cs`` is a scene-linear colour space: not data, scene-referred, and linear by its
    ``encoding`` when it has one, else by being the ``scene_linear`` role or by OCIO's own test
    (``isColorSpaceLinear``, which evaluates the space's transform; it needs ``config``)."""
    import PyOpenColorIO as ocio

    if cs.isData() or cs.getReferenceSpaceType() != ocio.REFERENCE_SPACE_SCENE:
        return False
    if cs.getEncoding():
        return cs.getEncoding() == "scene-linear"
    if config is None:
        return False
    role = config.getRoleColorSpace("scene_linear")
    if role and config.getCanonicalName(role) == cs.getName():
        return True
    try:
        return bool(config.isColorSpaceLinear(cs.getName(), ocio.REFERENCE_SPACE_SCENE))
    except (ocio.Exception, ocio.ExceptionMissingFile):  # a transform OCIO cannot build (a missing LUT): not usable
        return False


def spaces(config=None, *, include_inactive: bool = False) -> list[str]:
    """Names of the config's scene-linear colour spaces, the ones usable as working spaces (active ones
    unless ``include_inactive``: a config's ``inactive_colorspaces`` are still usable by name)."""
    import PyOpenColorIO as ocio

    cfg = load_config(config)
    which = ocio.COLORSPACE_ALL if include_inactive else ocio.COLORSPACE_ACTIVE
    found = cfg.getColorSpaces(ocio.SEARCH_REFERENCE_SPACE_SCENE, which)
    return [cs.getName() for cs in found if is_scene_linear(cs, cfg)]


def working_space(name: str, config=None, *, suggest: str = "input-space") -> WorkingSpace:
    """Resolve ``name`` (a colour space name or alias of the config) to a :class:`WorkingSpace`.

    A space that is not scene-linear is refused (:class:`~relight.errors.UnknownName`) with the list of
    the linear ones; when it is a per-channel curve over a linear gamut (:func:`linearisation`), the
    message also names the config's scene-linear space of that gamut and how to use it: ``suggest``
    ``"input-space"`` (relight the pixels with ``--input-space``) or ``"process-space"`` (an export:
    the look's process space converts them). A config with no route to XYZ is a
    :class:`~relight.errors.UsageError` naming ``--primaries``.
    """
    cfg = load_config(config)
    cs = cfg.getColorSpace(str(name))
    if cs is None:
        raise UnknownName(f"unknown colour space {name!r}; {_listing(cfg)}")
    if not is_scene_linear(cs, cfg):
        hint = _linear_counterpart_hint(cfg, cs, suggest)
        raise UnknownName(f"not a scene-linear colour space {name!r}{hint}; {_listing(cfg)}")
    return WorkingSpace(cs.getName(), tuple(cs.getAliases()), to_xyz_d65(cfg, cs.getName()), config_name(cfg))


def _listing(cfg) -> str:
    names = spaces(cfg)
    if names:
        return "working spaces of this config: " + ", ".join(names)
    return f"{config_name(cfg)} has no scene-linear colour space (no working space)"


def _linear_counterpart_hint(cfg, cs, suggest: str) -> str:
    """': a log curve over the primaries of <linear>; use ...' for a curve + matrix space, else ''."""
    try:
        found = linearisation(cs.getName(), cfg)
    except UsageError:  # no route to XYZ: no counterpart to name
        return ""
    counterpart = linear_counterpart(found[1], cfg) if found is not None else None
    if counterpart is None:
        return ""
    kind = f"{cs.getEncoding()} curve" if cs.getEncoding() else "per-channel curve"
    if suggest == "process-space":
        how = (
            f"export in that space: --space {counterpart!r} (space= in Python); the look's process space "
            f"is that space, so OCIO converts {cs.getName()!r} pixels into it and back"
        )
    else:
        how = (
            f"relight in that space with this one as the input: --space {counterpart!r} "
            f"--input-space {cs.getName()!r} (space=, input_space= in Python)"
        )
    return f": a {kind} over the primaries of {counterpart!r}; {how}"


def linear_counterpart(rgb_to_xyz: np.ndarray, config=None, atol: float = 1e-9) -> str | None:
    """The first scene-linear space of the config whose RGB -> XYZ (D65) matrix is ``rgb_to_xyz``."""
    cfg = load_config(config)
    for name in spaces(cfg):
        try:
            m = to_xyz_d65(cfg, name)
        except ValueError:
            continue
        if np.allclose(m, rgb_to_xyz, rtol=0, atol=atol):
            return name
    return None


# --- matrices read from OCIO's processors ------------------------------------------------------------


def conversion_matrix(config, src: str, dst: str) -> np.ndarray:
    """The 3x3 matrix OCIO applies from ``src`` to ``dst``, in double precision.

    The processor's own ops are read back (``createGroupTransform``) and multiplied in float64, so the
    matrix is exact to the digits the config holds; a chain that is not only matrices is probed through
    the CPU processor (float32, about 1e-7) and checked to be linear (a ``ValueError`` otherwise).
    """
    processor = config.getProcessor(src, dst)
    exact = _exact_matrix(processor)
    if exact is not None:
        return exact
    cpu = processor.getDefaultCPUProcessor()
    probe = np.vstack([np.eye(3), [[0.18, 0.5, 2.0], [4.0, 0.03, 0.7]]]).astype(np.float32)
    mapped = np.array([cpu.applyRGB(list(map(float, v))) for v in probe])
    m = mapped[:3].T.astype(np.float64)
    if not np.allclose(mapped[3:], probe[3:] @ m.T, rtol=1e-4, atol=1e-6):
        raise ValueError(f"{src!r} -> {dst!r} is not a linear transform")
    return m


_matrix = conversion_matrix  # the name the export and older tests use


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


# --- the route to CIE XYZ ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Route:
    """How a config reaches D65 XYZ: OCIO's processor to ``space``, then ``post`` (float64)."""

    space: str
    post: np.ndarray
    how: str


def xyz_routes(config=None) -> list[Route]:
    """The config's routes to D65-adapted CIE XYZ, in the order they are tried (see the module doc)."""
    import PyOpenColorIO as ocio

    cfg = load_config(config)
    routes = []
    xyz = cfg.getColorSpace(cfg.getRoleColorSpace(XYZ_ROLE) or "")
    if xyz is not None:
        if xyz.getReferenceSpaceType() == ocio.REFERENCE_SPACE_SCENE:
            how = f"{XYZ_ROLE} role ({xyz.getName()})"
        else:
            vt = cfg.getDefaultSceneToDisplayViewTransform()
            how = f"{XYZ_ROLE} role ({xyz.getName()}, display-referred, through the view transform "
            how += f"{vt.getName() if vt is not None else '(none)'})"
        routes.append(Route(xyz.getName(), np.eye(3), how))
    aces = cfg.getRoleColorSpace(ACES_ROLE)
    if aces and cfg.getColorSpace(aces) is not None:
        how = f"{ACES_ROLE} role ({cfg.getCanonicalName(aces)}), then ACES2065-1 -> D65 XYZ (Bradford)"
        routes.append(Route(cfg.getCanonicalName(aces), AP0_TO_XYZ_D65, how))
    return routes


def route_for(config, name: str) -> tuple[Route, np.ndarray]:
    """``(route, rgb_to_xyz)`` for the space ``name``: the first route whose chain from it is linear."""
    import PyOpenColorIO as ocio

    cfg = load_config(config)
    routes, why = xyz_routes(cfg), []
    for route in routes:
        try:
            return route, route.post @ conversion_matrix(cfg, name, route.space)
        except (ValueError, ocio.Exception, ocio.ExceptionMissingFile) as exc:  # a tone-mapping view, a missing LUT
            why.append(f"{route.how}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    reason = "; ".join(why) if why else f"neither an {ACES_ROLE} nor a {XYZ_ROLE} role"
    raise UsageError(
        f"{config_name(cfg)} has no route to CIE XYZ for {name!r} ({reason}): state its primaries with "
        f"--primaries '{name}=PRIMARIES' (a colour-science colourspace such as 'ITU-R BT.709', "
        "xr,yr,xg,yg,xb,yb[,xw,yw], or the 9 numbers of its RGB->XYZ matrix; primaries= in Python) in "
        "`relight ocio spaces` or `relight ocio export`, whose config then holds that route"
    )


def to_xyz_d65(config, name: str) -> np.ndarray:
    """RGB -> D65 XYZ of the space ``name``, through the first of :func:`xyz_routes` that is linear."""
    return route_for(config, name)[1]


_to_xyz_d65 = to_xyz_d65


# --- encoded spaces: a curve, then matrices ------------------------------------------------------------


def linearisation(name: str, config=None):
    """``(curve_processor, rgb_to_xyz)`` for a colour space that is per-channel curves, then matrices.

    The space's conversion to the XYZ route's space is read op by op (``createGroupTransform``): a
    leading run of per-channel curves (log, exponent, 1D LUT, range, CDL without saturation, ...)
    followed by offset-free matrices. ``curve_processor`` is OCIO's CPU processor of the curves alone:
    encoded values -> linear values in the space's own primaries. ``rgb_to_xyz`` is the float64 product
    of the matrices, taken to D65 XYZ as the working spaces' are. ``None`` for any other chain (a 3D
    LUT, matrices before curves, a clamp after them, no curve at all) and for display-referred or data
    spaces; a :class:`~relight.errors.UsageError` when the config has no route to XYZ.
    """
    import PyOpenColorIO as ocio

    cfg = load_config(config)
    cs = cfg.getColorSpace(str(name))
    if cs is None or cs.isData() or cs.getReferenceSpaceType() != ocio.REFERENCE_SPACE_SCENE:
        return None
    routes = xyz_routes(cfg)
    if not routes:
        route_for(cfg, cs.getName())  # raises the refusal that says how to state primaries
    for route in routes:
        found = _curves_then_matrices(cfg, cs.getName(), route)
        if found is not None:
            return found
    return None


def _curves_then_matrices(cfg, name: str, route: Route):
    import PyOpenColorIO as ocio

    try:
        ops = list(cfg.getProcessor(name, route.space).createGroupTransform())
    except (ocio.Exception, ocio.ExceptionMissingFile):
        return None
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
    return cfg.getProcessor(group).getDefaultCPUProcessor(), route.post @ m[:3, :3]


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
