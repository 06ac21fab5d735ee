"""OCIO export of planned relights: CLF files, an ACES LMT variant, a config with one Look per relight.

A relight with global lights is one 3x3 matrix in its working space (``RelightPlan.matrix``, column
vectors), so it ships exactly: a CLF ``Matrix`` written by OCIO's own writer, and a Look whose process
space is the working space (OCIO converts any input into it and back). Methods that are not a matrix
are refused: no exact transform exists for them. See docs/ocio.md.
"""

from __future__ import annotations

import copy
import json
import os
import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CLF_FORMAT = "Academy/ASC Common LUT Format"
#: The oldest built-in studio config with the aliases relight uses (profile 2.1): OCIO >= 2.1 reads the output.
BASE_CONFIG = "studio-config-v1.0.0_aces-v1.3_ocio-v2.1"
CONFIG_FILE = "config.ocio"
ARCHIVE_FILE = "config.ocioz"
ACES = "aces_interchange"
_NAME_OK = re.compile(r"^[A-Za-z0-9_.][A-Za-z0-9_.\-]*$")


@dataclass(frozen=True)
class RelightSpec:
    """One relight to export: the options of ``relight.plan_relight`` plus a look name."""

    source: str
    target: str
    space: str = "lin_rec709"
    method: str = "bilinear"
    coefficients: str | None = None
    alpha: tuple[float, float, float] | None = None
    blend: float | None = None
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


def sanitise_name(text: str) -> str:
    """A valid look name from free text: every character but letters, digits, ``_ . -`` becomes ``_``,
    runs of ``_`` collapse, and a leading ``-`` or ``+`` is dropped (OCIO's looks syntax uses ``, : |``
    as separators and a leading ``+``/``-`` as a direction)."""
    name = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_.\-]", "_", text)).strip("_").lstrip("-")
    if not name:
        raise ValueError(f"cannot make a look name from {text!r}")
    return name


def check_name(name: str) -> str:
    """Refuse a user-given look name that OCIO's looks syntax would split or read as a direction."""
    if not _NAME_OK.match(name):
        raise ValueError(
            f"look name {name!r} is not valid: use letters, digits, '_', '.' or '-', not starting with '-' or '+'"
        )
    return name


def default_name(spec: RelightSpec, space_name: str) -> str:
    parts = [str(spec.source), "to", str(spec.target), spec.method]
    if spec.coefficients:
        parts.append(spec.coefficients)
    if spec.alpha is not None:
        parts.append("alpha_" + "_".join(f"{v:g}" for v in spec.alpha))
    if spec.blend is not None:
        parts.append(f"blend_{spec.blend:g}")
    parts.append(space_name)
    return sanitise_name("_".join(parts).replace(",", "-"))


def load_preset(path) -> list[RelightSpec]:
    """A JSON or YAML file holding a list of relights: ``{from, to, space, method, coefficients, alpha,
    blend, name}`` each (``from`` and ``to`` required)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"preset file not found: {path}")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # json.JSONDecodeError, yaml.YAMLError
        raise ValueError(f"cannot read preset {path}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, list) or not data or not all(isinstance(d, dict) for d in data):
        raise ValueError(f"preset {path} must be a non-empty list of relights ({{from: ..., to: ...}} each)")
    return [_spec_from(d, f"{path} entry {i + 1}") for i, d in enumerate(data)]


def _spec_from(d: dict, where: str) -> RelightSpec:
    known = {"from", "to", "space", "method", "coefficients", "alpha", "blend", "name"}
    if unknown := sorted(set(d) - known):
        raise ValueError(f"{where}: unknown keys {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    if "from" not in d or "to" not in d:
        raise ValueError(f"{where}: 'from' and 'to' are required")
    light = lambda v: ",".join(f"{x:g}" for x in v) if isinstance(v, (list, tuple)) else str(v)  # noqa: E731
    alpha = d.get("alpha")
    if alpha is not None and (not isinstance(alpha, (list, tuple)) or len(alpha) != 3):
        raise ValueError(f"{where}: alpha must be three numbers")
    return RelightSpec(
        light(d["from"]),
        light(d["to"]),
        space=str(d.get("space", "lin_rec709")),
        method=str(d.get("method", "bilinear")),
        coefficients=d.get("coefficients"),
        alpha=tuple(float(v) for v in alpha) if alpha is not None else None,
        blend=float(d["blend"]) if d.get("blend") is not None else None,
        name=d.get("name"),
    )


def _light_arg(text: str):
    """``"0.4,0.9,1.0"`` -> an RGB triple; anything else (a name, 3200K, a file) as given."""
    try:
        values = [float(v) for v in str(text).split(",")]
    except ValueError:
        return text
    return tuple(values) if len(values) == 3 else text


def plan_matrix(spec: RelightSpec, cfg):
    """Plan ``spec`` in ``cfg`` and return the plan; refuse a relight that is not one matrix."""
    from .engine import plan_relight

    plan = plan_relight(
        _light_arg(spec.source),
        _light_arg(spec.target),
        space=spec.space,
        method=spec.method,
        coefficients=spec.coefficients,
        alpha=spec.alpha,
        blend=spec.blend,
        config=cfg,
    )
    if plan.matrix is None:
        is_map = plan.source.map is not None or plan.target.map is not None
        why = "a per-pixel light map is not one light" if is_map else f"method {plan.method} works per pixel"
        raise ValueError(
            f"no exact OCIO transform exists for this relight: {why}, not one 3x3 matrix; "
            "export a matrix method (classical, bilinear, cat:*, spectral:mallett2019, spectral-fit) with global lights"
        )
    return plan


def describe(spec: RelightSpec, plan) -> str:
    k = spec.coefficients or ("computed from CMFs for the space" if plan.method == "bilinear" else None)
    parts = [
        f"relight from {plan.source.name} (rgb {_fmt(plan.source.rgb)})"
        f" to {plan.target.name} (rgb {_fmt(plan.target.rgb)})",
        f"method {plan.method}",
    ]
    if k:
        parts.append(f"coefficients {k}")
    if spec.alpha is not None:
        parts.append(f"alpha {_fmt(spec.alpha)}")
    if spec.blend is not None:
        parts.append(f"blend {spec.blend:g}")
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


def build(specs: list[RelightSpec], config=None, preview_view: bool = False) -> Export:
    """Plan every relight and extend a copy of ``config`` (default :data:`BASE_CONFIG`) with its Look."""
    import PyOpenColorIO as ocio

    from .spaces import _matrix, load_config

    if not specs:
        raise ValueError("nothing to export: give --from/--to or a preset")
    base = load_config(config) if config is not None else ocio.Config.CreateFromBuiltinConfig(BASE_CONFIG)
    cfg = copy.deepcopy(base)  # an editable copy; the cached built-in config stays untouched
    _portable_search_path(cfg, base)
    aces = cfg.getRoleColorSpace(ACES)
    out = Export(cfg)
    seen = {lk.getName() for lk in cfg.getLooks()}
    display = cfg.getDefaultDisplay()
    preview = (display, cfg.getDefaultView(display)) if preview_view and display else None
    for spec in specs:
        plan = plan_matrix(spec, cfg)
        name = check_name(spec.name) if spec.name else default_name(spec, spec.space)
        if name in seen:
            raise ValueError(
                f"look {name!r} is defined twice (or exists in the config): give each relight its own name"
            )
        seen.add(name)
        text = describe(spec, plan)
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
    export.groups[file_name].write(formatName=CLF_FORMAT, fileName=str(path), config=export.config)
    return path


def write(export: Export, out_dir, archive: bool = True) -> list[Path]:
    """Write the CLF files, the config and (when the config allows it) the ``.ocioz`` archive."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for fname in export.groups:
        written.append(write_clf(export, fname, out_dir))
    cfg = export.config
    cfg.setWorkingDir(str(out_dir))
    cfg.validate()
    cfg.serialize(str(out_dir / CONFIG_FILE))
    written.append(out_dir / CONFIG_FILE)
    if archive:
        if not cfg.isArchivable():
            raise ValueError("this config cannot be archived (.ocioz): its search paths leave the config folder")
        cfg.archive(str(out_dir / ARCHIVE_FILE))
        written.append(out_dir / ARCHIVE_FILE)
    return written


def export(specs, out_dir, config=None, preview_view=False, archive=True) -> Export:
    """Plan, build and write: the whole ``relight ocio export``."""
    ex = build(list(specs), config=config, preview_view=preview_view)
    write(ex, out_dir, archive=archive)
    return ex


def spaces_report(config=None) -> dict:
    """The import side: the config's roles and each working space's matrices, read from the config."""
    from .spaces import config_name, load_config, spaces, working_space

    cfg = load_config(config)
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
