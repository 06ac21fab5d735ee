"""OCIO export of planned relights: CLF files, an ACES LMT variant, a config with one Look per relight.

A relight with global lights is one 3x3 matrix in its working space (``RelightPlan.matrix``, column
vectors), so it ships exactly: a CLF ``Matrix`` written by OCIO's own writer, and a Look whose process
space is the working space (OCIO converts any input into it and back). Methods that are not a matrix
are refused (:class:`relight.errors.NotExportable`): no exact transform exists for them. See docs/ocio.md.

What to export is a list of :class:`Look`: a :class:`relight.request.RelightRequest` and a look name
(None: made from the request). :func:`build` checks every request (:meth:`RelightRequest.checked`, in
the config being extended) before it plans any, and raises only :class:`relight.errors.RelightError`s.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import re
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .engine import plan_request
from .errors import NotExportable, RelightError, UsageError, WriteError
from .request import RelightRequest

CLF_FORMAT = "Academy/ASC Common LUT Format"
#: The oldest built-in studio config with the aliases relight uses (profile 2.1): OCIO >= 2.1 reads the output.
BASE_CONFIG = "studio-config-v1.0.0_aces-v1.3_ocio-v2.1"
CONFIG_FILE = "config.ocio"
ARCHIVE_FILE = "config.ocioz"
ACES = "aces_interchange"
_NAME_OK = re.compile(r"^[A-Za-z0-9_.][A-Za-z0-9_.\-]*$")
_PRESET_KEYS = {"from", "to", "space", "method", "coefficients", "alpha", "blend", "name"}


class Look(NamedTuple):
    """One relight to export: the request, and its look name (None: :func:`default_name` of the request).

    A plain ``(request, name)`` tuple is the same thing.
    """

    request: RelightRequest
    name: str | None = None


@dataclass(frozen=True, eq=False)
class ExportedLook:
    name: str
    space: str
    matrix: np.ndarray  # working space, column vectors
    lmt_matrix: np.ndarray  # ACES2065-1 in and out
    description: str
    clf: str  # file names inside the output folder
    lmt_clf: str


@dataclass(eq=False)
class Export:
    config: object  # PyOpenColorIO.Config, with the looks added
    looks: list[ExportedLook] = field(default_factory=list)
    groups: dict = field(default_factory=dict)  # file name -> GroupTransform
    folder: Path | None = None  # where :func:`export` wrote it
    written: list[Path] = field(default_factory=list)  # the files :func:`export` wrote, in that folder


def _as_look(item) -> Look:
    if isinstance(item, RelightRequest):
        return Look(item)
    if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], RelightRequest):
        return Look(*item)
    raise TypeError(f"expected a relight.ocio.Look (RelightRequest, name), got {type(item).__name__}")


def sanitise_name(text: str) -> str:
    """A valid look name from free text: every character but letters, digits, ``_ . -`` becomes ``_``,
    runs of ``_`` collapse, and a leading ``-`` or ``+`` is dropped (OCIO's looks syntax uses ``, : |``
    as separators and a leading ``+``/``-`` as a direction)."""
    name = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_.\-]", "_", text)).strip("_").lstrip("-")
    if not name:
        raise UsageError(f"cannot make a look name from {text!r}")
    return name


def check_name(name: str) -> str:
    """Refuse a user-given look name that OCIO's looks syntax would split or read as a direction."""
    if not isinstance(name, str) or not _NAME_OK.match(name):
        raise UsageError(
            f"look name {name!r} is not valid: use letters, digits, '_', '.' or '-', not starting with '-' or '+'"
        )
    return name


def _light_text(light) -> str:
    if isinstance(light, (list, tuple, np.ndarray)):
        return ",".join(f"{float(x):g}" for x in light)
    return str(light)


def default_name(request: RelightRequest, space_name: str | None = None) -> str:
    """The look name made from a request: ``<from>_to_<to>_<method>[_<coefficients>][_alpha_..][_blend_..]_<space>``."""
    parts = [_light_text(request.source), "to", _light_text(request.target), request.method]
    if request.coefficients:
        parts.append(request.coefficients)
    if request.alpha is not None:
        parts.append("alpha_" + "_".join(f"{v:g}" for v in request.alpha))
    if request.blend is not None:
        parts.append(f"blend_{request.blend:g}")
    parts.append(space_name or request.space)
    return sanitise_name("_".join(parts).replace(",", "-"))


def load_preset(path) -> list[Look]:
    """A JSON or YAML file holding a list of relights: ``{from, to, space, method, coefficients, alpha,
    blend, name}`` each (``from`` and ``to`` required); one :class:`Look` each."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"preset file not found: {path}")
    try:
        text = path.read_text()
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError
        raise UsageError(f"cannot read preset {path}: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None
    if not isinstance(data, list) or not data or not all(isinstance(d, dict) for d in data):
        raise UsageError(f"preset {path} must be a non-empty list of relights ({{from: ..., to: ...}} each)")
    return [_look_from(d, f"{path} entry {i + 1}") for i, d in enumerate(data)]


def _look_from(d: dict, where: str) -> Look:
    if unknown := sorted(set(d) - _PRESET_KEYS, key=str):
        raise UsageError(
            f"{where}: unknown keys {', '.join(map(str, unknown))} (known: {', '.join(sorted(_PRESET_KEYS))})"
        )
    if "from" not in d or "to" not in d:
        raise UsageError(f"{where}: 'from' and 'to' are required")
    alpha = d.get("alpha")
    if alpha is not None and (not isinstance(alpha, (list, tuple)) or len(alpha) != 3):
        raise UsageError(f"{where}: alpha must be three numbers")
    try:
        request = RelightRequest(
            _light_text(d["from"]),
            _light_text(d["to"]),
            space=str(d.get("space", "lin_rec709")),
            method=str(d.get("method", "bilinear")),
            coefficients=d.get("coefficients"),
            alpha=tuple(float(v) for v in alpha) if alpha is not None else None,
            blend=float(d["blend"]) if d.get("blend") is not None else None,
        )
    except (TypeError, ValueError) as exc:
        raise UsageError(f"{where}: {exc}") from None
    name = d.get("name")
    return Look(request, str(name) if name is not None else None)


def _config(config=None):
    """The config to extend: ``config`` (a file or a Config), else a fresh :data:`BASE_CONFIG`."""
    import PyOpenColorIO as ocio

    from .spaces import load_config

    if config is None:
        return ocio.Config.CreateFromBuiltinConfig(BASE_CONFIG)
    try:
        return load_config(config)
    except RelightError:
        raise
    except ValueError as exc:  # not found, not readable: the command line's config
        raise UsageError(str(exc).splitlines()[0]) from None


def plan_matrix(request: RelightRequest, cfg):
    """Plan ``request`` in ``cfg`` and return the plan; :class:`NotExportable` when it is not one matrix."""
    if isinstance(request, tuple):  # a Look
        request = request[0]
    try:
        plan = plan_request(request, config=cfg)
    except RelightError:
        raise
    except ValueError as exc:  # the engine's own: a bad light, space or option of this request
        raise UsageError(str(exc).splitlines()[0]) from None
    if plan.matrix is None:
        is_map = plan.source.map is not None or plan.target.map is not None
        why = "a per-pixel light map is not one light" if is_map else f"method {plan.method} works per pixel"
        raise NotExportable(
            f"no exact OCIO transform exists for this relight: {why}, not one 3x3 matrix; "
            "export a matrix method (classical, bilinear, cat:*, spectral:mallett2019, spectral-fit) with global lights"
        )
    return plan


def describe(request: RelightRequest, plan) -> str:
    """The look's description: the lights (name and rgb), the method and its options, the working space."""
    k = request.coefficients or ("computed from CMFs for the space" if plan.method == "bilinear" else None)
    parts = [
        f"relight from {plan.source.name} (rgb {_fmt(plan.source.rgb)})"
        f" to {plan.target.name} (rgb {_fmt(plan.target.rgb)})",
        f"method {plan.method}",
    ]
    if k:
        parts.append(f"coefficients {k}")
    if request.alpha is not None:
        parts.append(f"alpha {_fmt(request.alpha)}")
    if request.blend is not None:
        parts.append(f"blend {request.blend:g}")
    parts.append(f"working space {plan.space.name}")
    return "; ".join(parts) + " (generated by relight)"


def _fmt(v) -> str:
    return ", ".join(f"{float(x):.6g}" for x in v)


def matrix_group(m: np.ndarray, name: str, description: str, descriptor: str):
    """A GroupTransform holding one exact MatrixTransform (3x3 padded to 4x4) with CLF metadata."""
    import PyOpenColorIO as ocio

    m44 = np.eye(4)
    m44[:3, :3] = m
    group = ocio.GroupTransform()
    group.appendTransform(ocio.MatrixTransform(matrix=[float(v) for v in m44.ravel()]))
    md = group.getFormatMetadata()
    md.setName(name)
    digest = ",".join(repr(float(v)) for v in m.ravel())
    md.setID(str(uuid.uuid5(uuid.NAMESPACE_URL, f"relight:{name}:{digest}")))  # deterministic
    md.addChildElement("Description", description)
    md.addChildElement("InputDescriptor", descriptor)
    md.addChildElement("OutputDescriptor", descriptor)
    return group


def build(looks, config=None, preview_view: bool = False, *, files: bool = True) -> Export:
    """Check and plan every look and extend a copy of ``config`` (default :data:`BASE_CONFIG`) with them.

    ``looks``: :class:`Look` items, ``(request, name)`` pairs, or bare requests (named by
    :func:`default_name`). Every request is checked (:meth:`RelightRequest.checked`, in this config; a
    request's own ``config`` is not used) and every name validated before anything is planned. Raises
    :class:`relight.errors.UsageError` (a bad or duplicate name, an unknown light, space or method:
    :class:`~relight.errors.UnknownName`) or :class:`~relight.errors.NotExportable` (not one matrix).
    ``files=False`` refuses lights that are files (SPD, image map): what a service must not open.
    """
    import PyOpenColorIO as ocio

    from .spaces import _matrix

    looks = [_as_look(item) for item in looks]
    if not looks:
        raise UsageError("nothing to export: give --from/--to or a preset")
    base = _config(config)
    seen = {lk.getName() for lk in base.getLooks()}
    named = []
    for request, name in looks:
        dataclasses.replace(request, config=base).checked(files=files)
        name = check_name(name) if name else default_name(request)
        if name in seen:
            raise UsageError(
                f"look {name!r} is defined twice (or exists in the config): give each relight its own name"
            )
        seen.add(name)
        named.append((request, name))
    cfg = copy.deepcopy(base)  # an editable copy; the cached built-in config stays untouched
    _portable_search_path(cfg, base)
    aces = cfg.getRoleColorSpace(ACES)
    out = Export(cfg)
    display = cfg.getDefaultDisplay()
    preview = (display, cfg.getDefaultView(display)) if preview_view and display else None
    for request, name in named:
        plan = plan_matrix(request, cfg)
        text = describe(request, plan)
        if aces:
            to_ws = _matrix(cfg, aces, plan.space.name)
            lmt = np.linalg.inv(to_ws) @ plan.matrix @ to_ws
        else:
            lmt = None
        look = ExportedLook(name, plan.space.name, plan.matrix, lmt, text, f"{name}.clf", f"{name}_lmt.clf")
        out.groups[look.clf] = matrix_group(plan.matrix, name, text, plan.space.name)
        if lmt is not None:
            out.groups[look.lmt_clf] = matrix_group(lmt, f"{name}_lmt", f"ACES LMT: {text}", aces)
        transform = ocio.FileTransform(src=look.clf, interpolation=ocio.INTERP_LINEAR)
        cfg.addLook(ocio.Look(name=name, processSpace=plan.space.name, transform=transform, description=text))
        if preview:
            _add_preview_view(cfg, *preview, name)
        out.looks.append(look)
    return out


def _portable_search_path(cfg, base) -> None:
    """CLF files live beside the written config ('.'); a user's relative LUT folders become absolute."""
    root = base.getWorkingDir()
    paths = [p for p in base.getSearchPaths() if p not in ("", ".")]
    cfg.clearSearchPaths()
    cfg.addSearchPath(".")
    for p in paths:
        cfg.addSearchPath(p if os.path.isabs(p) or "$" in p or not root else os.path.join(root, p))


def _add_preview_view(cfg, display: str, view: str, look: str) -> None:
    """A view of ``display`` that is its ``view`` with the look applied."""
    cs = cfg.getDisplayViewColorSpaceName(display, view)
    cs = display if cs == "<USE_DISPLAY_NAME>" else cs
    name = f"{view} ({look})"
    cfg.addDisplayView(display, name, cfg.getDisplayViewTransformName(display, view), cs, look, "", "")
    if cfg.getActiveViews():
        cfg.setActiveViews(f"{cfg.getActiveViews()}, {name}")


def write_clf(export: Export, file_name: str, out_dir) -> Path:
    """Write one of the export's CLF files (``export.groups[file_name]``) into ``out_dir``."""
    path = Path(out_dir) / file_name
    try:
        export.groups[file_name].write(formatName=CLF_FORMAT, fileName=str(path), config=export.config)
    except Exception as exc:  # PyOpenColorIO.Exception: the file could not be written
        raise WriteError(f"{path}: cannot write: {exc}") from exc
    return path


def write(export: Export, out_dir, archive: bool = True) -> list[Path]:
    """Write the CLF files, the config and (when the config allows it) the ``.ocioz`` archive into
    ``out_dir`` (created); returns their paths."""
    import PyOpenColorIO as ocio

    out_dir = Path(out_dir)
    cfg = export.config
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"{out_dir}: cannot create the folder: {exc.strerror or exc}") from exc
    written = [write_clf(export, fname, out_dir) for fname in export.groups]
    cfg.setWorkingDir(str(out_dir))
    if archive and not cfg.isArchivable():
        raise UsageError("this config cannot be archived (.ocioz): its search paths leave the config folder")
    try:
        cfg.validate()
    except ocio.Exception as exc:  # the config given to extend is not valid
        raise UsageError(f"the OCIO config to extend is not valid: {str(exc).splitlines()[0]}") from None
    for name, save in ((CONFIG_FILE, cfg.serialize), (ARCHIVE_FILE, cfg.archive)):
        if name == ARCHIVE_FILE and not archive:
            continue
        try:
            save(str(out_dir / name))
        except Exception as exc:  # PyOpenColorIO.Exception, OSError
            raise WriteError(f"{out_dir / name}: cannot write: {exc}") from exc
        written.append(out_dir / name)
    return written


def export(
    looks, output, *, config=None, preview_view: bool = False, archive: bool = True, overwrite: bool = False
) -> Export:
    """Check, plan, build and write: the whole ``relight ocio export``, into the folder ``output``.

    The folder must be new or empty (``overwrite``: write into it anyway) and its parent must exist. The
    files are written to a temporary folder beside it, then moved in: a failure leaves nothing partial.
    Returns the :class:`Export`, with ``folder`` and ``written`` set.
    """
    out = Path(os.path.abspath(output))
    if out.is_file():
        raise UsageError(f"-o must be a folder, {out} is a file")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise UsageError(f"{out} is not empty; pass --overwrite to write into it")
    if not out.parent.is_dir():
        raise UsageError(f"output folder's parent does not exist: {out.parent}")
    ex = build(looks, config=config, preview_view=preview_view)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=".relight-ocio-", dir=out.parent))  # nothing partial is left in out
    except OSError as exc:
        raise WriteError(f"{out.parent}: cannot write: {exc.strerror or exc}") from exc
    try:
        written = write(ex, tmp, archive=archive)
        out.mkdir(exist_ok=True)
        for path in written:
            os.replace(path, out / path.name)
            ex.written.append(out / path.name)
    except OSError as exc:
        raise WriteError(f"{exc.filename or out}: {exc.strerror or exc}") from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ex.folder = out
    ex.config.setWorkingDir(str(out))
    return ex


def spaces_report(config=None) -> dict:
    """The import side: the config's roles and each working space's matrices, read from the config."""
    from .spaces import config_name, load_config, spaces, working_space

    try:
        cfg = load_config(config)
    except RelightError:
        raise
    except ValueError as exc:  # not found, not readable
        raise UsageError(str(exc).splitlines()[0]) from None
    roles = {r: cfg.getRoleColorSpace(r) for r in ("scene_linear", ACES, "cie_xyz_d65_interchange")}
    result = {"config": config_name(cfg), "roles": {k: v for k, v in roles.items() if v}, "spaces": []}
    for name in spaces(cfg):
        try:
            ws = working_space(name, config=cfg)
        except ValueError as exc:
            result["spaces"].append({"name": name, "error": str(exc)})
            continue
        result["spaces"].append(
            {"name": ws.name, "aliases": list(ws.aliases), "rgb_to_xyz_d65": ws.rgb_to_xyz.tolist()}
        )
    return result
