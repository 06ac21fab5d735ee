"""Export planned relights as CLF files, ACES LMTs and an OCIO config that drops into a studio pipeline.

A relight with global lights is one 3x3 matrix in its working space, so it ships exactly: a CLF
``Matrix`` written by OCIO, and a Look whose process space is the working space (OCIO converts any
input into it and back). A per-pixel method is refused unless baked (:mod:`relight.ocio.bake`); a
light map cannot be baked. Three outputs (``mode``):

- ``config``: the config being extended (``config=``, else the requests' own, else ``$OCIO``, else
  :data:`BASE_CONFIG`) with one Look per relight, made self-contained: the files it references are
  copied beside it and its search path is kept (:mod:`relight.ocio.config_files`), its leading comments
  kept, and the written file is loaded back and every processor built; plus the ``.ocioz`` when it can
  be archived;
- ``fragment``: the CLFs, ``looks.yaml`` (the ``looks:`` entries to paste), ``relight_looks.ocio`` and
  ``merge.ociom`` for ``ociomergeconfigs`` (OCIO >= 2.5), merged here once to check the result;
- ``clf``: the CLF files alone.

Every LMT gets an AMF ``lookTransform`` snippet (``<name>_lmt.amf.xml``). :func:`build` checks every
request (:meth:`RelightRequest.checked`, in the config being extended) before it plans any, and raises
only :class:`relight.errors.RelightError`.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RelightError, UsageError, WriteError
from .bake import LOG_SIZE
from .bake import bake as bake_plan
from .clf import FLAVOURS, amf_look_transform, annotate, clf_text, matrix_transform, write_text
from .config_files import (
    archive_config_file,
    copy_referenced,
    leading_comments,
    needs_newer_ocio,
    outside_entries_made_absolute,
    portability,
    unpack_archive,
    verify,
)
from .fragment import write_fragment
from .looks import as_look, check_name, default_name, describe, plan_look
from .missing import broken_by_missing, missing_files

#: The oldest built-in studio config with the aliases relight uses (profile 2.1): OCIO >= 2.1 reads the output.
BASE_CONFIG = "studio-config-v1.0.0_aces-v1.3_ocio-v2.1"
CONFIG_FILE, ARCHIVE_FILE = "config.ocio", "config.ocioz"
MODES = ("config", "fragment", "clf")
ACES = "aces_interchange"
#: Outputs that need a newer OCIO than this get a warning (2.2: the oldest OCIO that reads .ocioz).
WARN_ABOVE = (2, 2)


@dataclass(frozen=True, eq=False)
class ExportedLook:
    name: str
    space: str
    matrix: np.ndarray | None  # working space, column vectors; None when baked
    lmt_matrix: np.ndarray | None  # ACES2065-1 in and out
    description: str
    clf: str  # file names inside the output folder
    lmt_clf: str
    bake: object = None  # relight.ocio.bake.Bake when baked
    look: str | None = None  # the OCIO look applying it (default: name) and the context it needs
    context: tuple = ()


@dataclass(eq=False)
class Base:
    """The config being extended, where it came from, and what of its file an export keeps."""

    config: object
    source: str | None = None  # a file or ocio:// URI (the merge file names it), None for a Config
    comments: str = ""
    unpacked: object = None  # the TemporaryDirectory of an unpacked .ocioz


@dataclass(eq=False)
class Export:
    config: object  # PyOpenColorIO.Config, with the looks added
    looks: list[ExportedLook] = field(default_factory=list)
    groups: dict = field(default_factory=dict)  # file name -> GroupTransform
    folder: Path | None = None  # where :func:`export` wrote it
    written: list[Path] = field(default_factory=list)  # the files :func:`export` wrote, in that folder
    base: Base | None = None
    mode: str = "config"
    flavour: str = "smpte"
    clf_search_path: str | None = None  # fragment: where the merged config finds the CLFs
    warnings: list[str] = field(default_factory=list)


def base_config(config=None, looks=()) -> Base:
    """The config to extend: ``config``, else the one the requests name, else ``$OCIO``, else :data:`BASE_CONFIG`."""
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import URI_SCHEME, load_config

    if config is None:
        named = {str(lk.request.config) for lk in looks if lk.request.config is not None}
        if len(named) > 1:
            raise UsageError(f"the relights name different OCIO configs ({', '.join(sorted(named))}): give one config")
        config = named.pop() if named else (os.environ.get("OCIO") or None)
    if config is None:
        return Base(ocio.Config.CreateFromBuiltinConfig(BASE_CONFIG), URI_SCHEME + BASE_CONFIG)
    if isinstance(config, ocio.Config):
        return Base(config)
    source = os.fspath(config)
    if source.startswith(URI_SCHEME):
        return Base(load_config(source), source)
    if source.lower().endswith(".ocioz") and os.path.isfile(source):
        unpacked = unpack_archive(source)  # its LUTs become files the export can copy
        path = archive_config_file(unpacked.name)
        return Base(load_config(path), os.path.abspath(source), leading_comments(path), unpacked)
    return Base(load_config(source), os.path.abspath(source), leading_comments(source))


def build(
    looks,
    config=None,
    preview_view: bool = False,
    *,
    files: bool = True,
    primaries=None,
    bake: bool = False,
    bake_size: int = LOG_SIZE,
    bake_layout: str = "auto",
    flavour: str = "smpte",
    mode: str = "config",
    clf_search_path: str | None = None,
) -> Export:
    """Check and plan every look and extend a copy of the base config (:func:`base_config`) with them.

    ``looks``: :class:`~relight.ocio.looks.Look` items, ``(request, name)`` pairs, or bare requests.
    ``primaries``: a statement (``'SPACE=PRIMARIES'``, :mod:`relight.colorimetry.stated_primaries`) for a config
    with no route to XYZ; alone (no looks) it exports the config with that route. ``bake``: bake
    per-pixel methods into a LUT (``bake_size``, ``bake_layout``: :func:`relight.ocio.bake.bake`).
    ``flavour``: ``smpte`` or ``academy`` CLFs. ``mode``: ``config``, ``fragment`` or ``clf``. Raises
    :class:`~relight.errors.UsageError` (:class:`~relight.errors.UnknownName` for an unknown light,
    space or method) or :class:`~relight.errors.NotExportable`; ``files=False`` refuses lights that are
    files (what a service must not open).
    """
    import PyOpenColorIO as ocio

    looks = [as_look(item) for item in looks]
    if mode not in MODES:
        raise UsageError(f"unknown export mode {mode!r}: {', '.join(MODES)}")
    if flavour not in FLAVOURS:
        raise UsageError(f"unknown CLF flavour {flavour!r}: {' or '.join(FLAVOURS)}")
    if not looks and (primaries is None or mode != "config"):
        raise UsageError("nothing to export: give --from/--to or a preset (or --primaries alone, for the config)")
    if preview_view and mode != "config":
        raise UsageError("--preview-view adds views to the exported config: not with --fragment or --clf-only")
    base = base_config(config, looks)
    cfg_in = base.config
    if primaries is not None:
        from relight.colorimetry.stated_primaries import with_stated_primaries

        cfg_in = with_stated_primaries(cfg_in, primaries)
        base = dataclasses.replace(base, config=cfg_in)
    named = check_looks(looks, cfg_in, files=files)
    cfg = copy.deepcopy(cfg_in)  # an editable copy; the cached config stays untouched
    outside_entries_made_absolute(cfg, cfg_in)
    entries = [p for p in cfg.getSearchPaths() if p]
    if "." not in {os.path.normpath(p) for p in entries}:
        entries.append(".")  # the CLF files live beside the written config
    cfg.clearSearchPaths()
    for entry in entries:
        cfg.addSearchPath(entry)
    out = Export(cfg, base=base, mode=mode, flavour=flavour, clf_search_path=clf_search_path)
    display = cfg.getDefaultDisplay()
    preview = (display, cfg.getDefaultView(display)) if preview_view and display else None
    for request, name in named:
        bake_options = dict(size=bake_size, layout=bake_layout) if bake else None
        look = add_relight(out, request, name, f"{name}.clf", bake=bake_options)
        transform = ocio.FileTransform(src=look.clf, interpolation=_interpolation(look))
        cfg.addLook(ocio.Look(name=name, processSpace=look.space, transform=transform, description=look.description))
        if preview:
            add_preview_view(cfg, *preview, name)
    return out


def check_looks(looks, cfg, *, files: bool = True) -> list[tuple]:
    """``(request, name)`` for each look, every request checked and every name valid and new."""
    from relight.colorimetry.spaces import working_space

    seen = {lk.getName() for lk in cfg.getLooks()}
    named = []
    for request, name in looks:
        working_space(request.space, cfg, suggest="process-space")  # the export's own advice first
        dataclasses.replace(request, config=cfg).checked(files=files)
        name = check_name(name) if name else default_name(request)
        if name in seen:
            raise UsageError(
                f"look {name!r} is defined twice (or exists in the config): give each relight its own name"
            )
        seen.add(name)
        named.append((request, name))
    return named


def add_relight(out: Export, request, name: str, clf: str, *, bake: dict | None = None, **look) -> ExportedLook:
    """Plan one relight in ``out.config`` and add its CLF (and ACES LMT) groups to ``out``; ``bake``:
    the options of :func:`relight.ocio.bake.bake` for a per-pixel plan (None: refuse one)."""
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import conversion_matrix

    cfg = out.config
    plan = plan_look(request, cfg, bake=bake is not None)
    text, ws, baked = describe(request, plan), plan.space.name, None
    if plan.matrix is not None:
        transforms = [matrix_transform(plan.matrix)]
    else:
        baked = bake_plan(plan, **bake)
        transforms = list(baked.transforms)
        text = text.removesuffix(" (generated by relight)") + f"; baked: {baked.summary()} (generated by relight)"
    stem = clf.removesuffix(".clf")
    out.groups[clf] = annotate(ocio.GroupTransform(transforms), os.path.basename(stem), text, ws)
    aces, lmt = cfg.getRoleColorSpace(ACES), None
    if aces:
        to_ws = conversion_matrix(cfg, aces, ws)
        if plan.matrix is not None:
            lmt = np.linalg.inv(to_ws) @ plan.matrix @ to_ws
            lmt_transforms = [matrix_transform(lmt)]
        else:
            lmt_transforms = [
                matrix_transform(to_ws),
                *copy.deepcopy(transforms),
                matrix_transform(np.linalg.inv(to_ws)),
            ]
        lmt_name = f"{os.path.basename(stem)}_lmt"
        group = ocio.GroupTransform(lmt_transforms)
        out.groups[f"{stem}_lmt.clf"] = annotate(
            group, lmt_name, f"ACES LMT: {text}", cfg.getCanonicalName(aces), lmt=True
        )
    exported = ExportedLook(name, ws, plan.matrix, lmt, text, clf, f"{stem}_lmt.clf", baked, **look)
    out.looks.append(exported)
    return exported


def _interpolation(look: ExportedLook):
    import PyOpenColorIO as ocio

    # a baked LUT is exact only with the tetrahedral interpolation it was made for
    return ocio.INTERP_TETRAHEDRAL if look.bake is not None else ocio.INTERP_LINEAR


def add_preview_view(cfg, display: str, view: str, look: str) -> None:
    """A view of ``display`` that is ``view`` with ``look`` applied first; the display's other views,
    its default and its active views stay as they were (the new view is added to a non-empty list)."""
    cs = cfg.getDisplayViewColorSpaceName(display, view)
    cs = display if cs == "<USE_DISPLAY_NAME>" else cs
    name = f"{view} ({look})"
    looks = ", ".join(x for x in (look, cfg.getDisplayViewLooks(display, view)) if x)
    vt = cfg.getDisplayViewTransformName(display, view)
    rule, text = cfg.getDisplayViewRule(display, view), cfg.getDisplayViewDescription(display, view)
    cfg.addDisplayView(display, name, vt, cs, looks, rule, text)
    active = names_of(cfg.getActiveViews())
    if not active:  # no list: every view is active, the new one too
        return
    if hasattr(cfg, "addActiveView"):  # OCIO >= 2.5
        cfg.addActiveView(name)
    else:
        cfg.setActiveViews(", ".join([*active, name]))


def names_of(value) -> list[str]:
    """Active displays or views as a list: OCIO >= 2.5 returns an iterator, older ones a string."""
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return list(value)


# --- writing ----------------------------------------------------------------------------------------


def write_clf(export: Export, file_name: str, out_dir) -> Path:
    """Write one of the export's CLF files (``export.groups[file_name]``) into ``out_dir``."""
    import PyOpenColorIO as ocio

    path = Path(out_dir) / file_name
    try:
        text = clf_text(export.groups[file_name], export.config, export.flavour)
        path.parent.mkdir(parents=True, exist_ok=True)
    except ocio.Exception as exc:
        raise WriteError(f"{path}: cannot write: {exc}") from exc
    except OSError as exc:
        raise WriteError(f"{path.parent}: cannot create the folder: {exc.strerror or exc}") from exc
    return write_text(path, text)


def write(export: Export, out_dir, archive: bool = True, *, final_dir=None) -> list[Path]:
    """Write the export into ``out_dir`` (created) and check it; returns the paths written.

    ``final_dir``: where the files will end up (:func:`export` writes to a temporary folder beside it):
    the fragment's merge file names it. Nothing is returned for an output that does not build: the
    written config is loaded back and every processor built, every look compared with its plan.
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"{out_dir}: cannot create the folder: {exc.strerror or exc}") from exc
    written = [write_clf(export, name, out_dir) for name in export.groups]
    written += _write_amf(export, out_dir)
    if export.mode == "clf":
        return written
    if export.mode == "fragment":
        return written + write_fragment(export, out_dir, Path(final_dir or out_dir))
    return written + _write_config(export, out_dir, archive)


def _write_amf(export: Export, out_dir: Path) -> list[Path]:
    written = []
    for look in export.looks:
        lmt = out_dir / look.lmt_clf
        if look.lmt_clf in export.groups:
            snippet = amf_look_transform(lmt, look.name, look.description)
            written.append(write_text(lmt.with_name(lmt.name.removesuffix(".clf") + ".amf.xml"), snippet))
    return written


def _write_config(export: Export, out_dir: Path, archive: bool) -> list[Path]:
    import PyOpenColorIO as ocio

    cfg = export.config
    written = copy_referenced(export.base.config, out_dir)
    cfg.setWorkingDir(str(out_dir))
    try:
        cfg.validate()
    except ocio.Exception as exc:  # the config given to extend is not valid
        raise UsageError(f"the OCIO config to extend is not valid: {str(exc).splitlines()[0]}") from None
    path = write_text(out_dir / CONFIG_FILE, export.base.comments + cfg.serialize())
    written.append(path)
    reloaded = ocio.Config.CreateFromFile(str(path))
    missing = missing_files(export.base.config)  # named in the source config's folders, not this staging one
    skip = broken_by_missing(reloaded) if missing else frozenset()
    _refuse_looks_needing(export, skip, missing)
    verify(reloaded, export.looks, skip=skip)
    for m in missing:
        export.warnings.append(f"{m.line()}; the exported config names it as the source does (mount or copy it)")
    if archive and missing:
        export.warnings.append(f"no {ARCHIVE_FILE}: it would lack {', '.join(repr(m.src) for m in missing)}")
    elif archive:
        reasons = portability(reloaded)
        if reasons or not reloaded.isArchivable():
            why = "; ".join(reasons) or "OCIO says it cannot be archived"
            export.warnings.append(f"no {ARCHIVE_FILE}: {why}")
        else:
            try:
                reloaded.archive(str(out_dir / ARCHIVE_FILE))
            except Exception as exc:  # PyOpenColorIO.Exception, OSError
                raise WriteError(f"{out_dir / ARCHIVE_FILE}: cannot write: {exc}") from exc
            written.append(out_dir / ARCHIVE_FILE)
    export.warnings.extend(version_warnings(reloaded))
    return written


def _refuse_looks_needing(export: Export, broken, missing) -> None:
    """A relight whose working space needs a missing file cannot be exported: refused, naming the file."""
    for look in export.looks:
        if f"colour space {look.space!r}" in broken:
            files = ", ".join(repr(m.src) for m in missing if f"colour space {look.space!r}" in m.users)
            raise UsageError(
                f"look {look.name!r}: its working space {look.space!r} needs {files}, which is missing; nothing "
                "exported (mount the LUT share, or export in a space that does not need it)"
            )


def version_warnings(cfg) -> list[str]:
    """A warning when reading the written config needs a newer OCIO than :data:`WARN_ABOVE`."""
    return needs_newer_ocio(cfg, CONFIG_FILE, WARN_ABOVE, f"ocio://{BASE_CONFIG}")


def export(
    looks, output, *, config=None, preview_view: bool = False, archive: bool = True, overwrite: bool = False, **options
) -> Export:
    """Check, plan, build and write: the whole ``relight ocio export``, into the folder ``output``.

    The folder must be new or empty (``overwrite``: write into it anyway) and its parent must exist. The
    files are written to a temporary folder beside it and checked, then moved in: a failure leaves
    nothing partial. ``options`` go to :func:`build`. Returns the :class:`Export`, with ``folder``,
    ``written`` and ``warnings`` set.
    """
    out = export_target(output, overwrite)
    ex = build(looks, config=config, preview_view=preview_view, **options)
    return finish(ex, out, archive)


def export_target(output, overwrite: bool = False) -> Path:
    """The output folder, absolute, once checked: new or empty (or ``overwrite``), its parent there."""
    out = Path(os.path.abspath(output))
    if out.is_file():
        raise UsageError(f"-o must be a folder, {out} is a file")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise UsageError(f"{out} is not empty; pass --overwrite to write into it")
    if not out.parent.is_dir():
        raise UsageError(f"output folder's parent does not exist: {out.parent}")
    return out


def finish(ex: Export, out: Path, archive: bool = True) -> Export:
    """Write ``ex`` into a temporary folder beside ``out``, check it, and move it into ``out``."""
    try:
        tmp = Path(tempfile.mkdtemp(prefix=".relight-ocio-", dir=out.parent))  # nothing partial is left in out
    except OSError as exc:
        raise WriteError(f"{out.parent}: cannot write: {exc.strerror or exc}") from exc
    try:
        written = write(ex, tmp, archive=archive, final_dir=out)
        out.mkdir(exist_ok=True)
        for path in written:
            dst = out / path.relative_to(tmp)
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, dst)
            ex.written.append(dst)
    except OSError as exc:
        raise WriteError(f"{exc.filename or out}: {exc.strerror or exc}") from exc
    except RelightError:
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if ex.base is not None and ex.base.unpacked is not None:
            ex.base.unpacked.cleanup()
    ex.folder = out
    ex.config.setWorkingDir(str(out))
    return ex
