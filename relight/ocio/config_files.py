"""A config and the files it references: find them, copy them beside an extended copy, check it builds.

A studio config references LUTs through FileTransforms (``srgb.spi1d``, a ``.spimtx`` in ``luts/``,
``${SHOT}.clf``) found on its search path, relative to its own folder. Extending it must keep that
working: :func:`copy_referenced` copies each file found through a relative search path entry to the same
relative place in the output (so the search path is kept as it is), files of a context-variable pattern
(``${SHOT}_grade.clf``) by globbing every value on disk; absolute entries and variables that name another
place are left pointing there (the output is then not self-contained, and :func:`portability` says so).
:func:`check_processors` builds every colour space's, view transform's, named transform's, look's and
display view's processor, which loads every file: an output that would fail in an application fails here.
"""

from __future__ import annotations

import glob
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path

from ..errors import UsageError, WriteError

_VARIABLE = re.compile(r"\$\{?(\w+)\}?")


def transforms_of(cfg):
    """``(where, transform)`` for every transform the config defines, groups opened."""
    import PyOpenColorIO as ocio

    def walk(where, t):
        if t is None:
            return
        if isinstance(t, ocio.GroupTransform):
            for child in t:
                yield from walk(where, child)
        else:
            yield where, t

    for cs in cfg.getColorSpaces(ocio.SEARCH_REFERENCE_SPACE_ALL, ocio.COLORSPACE_ALL):
        for d in (ocio.COLORSPACE_DIR_TO_REFERENCE, ocio.COLORSPACE_DIR_FROM_REFERENCE):
            yield from walk(f"colour space {cs.getName()!r}", cs.getTransform(d))
    for look in cfg.getLooks():
        yield from walk(f"look {look.getName()!r}", look.getTransform())
        yield from walk(f"look {look.getName()!r}", look.getInverseTransform())
    for vt in cfg.getViewTransforms():
        for d in (ocio.VIEWTRANSFORM_DIR_TO_REFERENCE, ocio.VIEWTRANSFORM_DIR_FROM_REFERENCE):
            yield from walk(f"view transform {vt.getName()!r}", vt.getTransform(d))
    for nt in cfg.getNamedTransforms(ocio.NAMEDTRANSFORM_ALL):
        for d in (ocio.TRANSFORM_DIR_FORWARD, ocio.TRANSFORM_DIR_INVERSE):
            yield from walk(f"named transform {nt.getName()!r}", nt.getTransform(d))


def file_sources(cfg) -> list[str]:
    """Every FileTransform ``src`` of the config (as written, variables unexpanded), once each."""
    import PyOpenColorIO as ocio

    seen = []
    for _, t in transforms_of(cfg):
        if isinstance(t, ocio.FileTransform) and t.getSrc() not in seen:
            seen.append(t.getSrc())
    return seen


def search_dirs(cfg) -> list[tuple[str, Path]]:
    """``(entry as written, folder)`` for each search path entry, variables expanded, relative to the
    config's working folder."""
    ctx = cfg.getCurrentContext()
    root = Path(cfg.getWorkingDir() or ".")
    out = []
    for entry in cfg.getSearchPaths():
        expanded = ctx.resolveStringVar(entry) if "$" in entry else entry
        out.append((entry, (root / expanded) if not os.path.isabs(expanded) else Path(expanded)))
    return out


def _inside(entry: str) -> bool:
    """A search path entry that names a folder inside the config's own (relative, no ``..``, no variable)."""
    norm = os.path.normpath(entry)
    return not os.path.isabs(entry) and "$" not in entry and norm != ".." and not norm.startswith(".." + os.sep)


def referenced_files(cfg) -> list[tuple[Path, str]]:
    """``(file on disk, its path relative to the output folder)`` for every file a FileTransform finds
    through a search path entry inside the config's folder; patterns with variables match every file."""
    found, dirs = {}, search_dirs(cfg)
    for src in file_sources(cfg):
        if os.path.isabs(src):
            continue
        pattern = _VARIABLE.sub("*", src) if "$" in src else None
        for entry, folder in dirs:
            if not _inside(entry):
                continue
            matches = sorted(glob.glob(str(folder / pattern))) if pattern else [str(folder / src)]
            for path in matches:
                if os.path.isfile(path):
                    rel = os.path.normpath(os.path.join(entry, os.path.relpath(path, folder)))
                    found.setdefault(rel, Path(path))
            if matches and not pattern and os.path.isfile(matches[0]):
                break  # the first entry that has the file is the one OCIO uses
    return [(path, rel) for rel, path in found.items()]


def copy_referenced(cfg, out_dir: Path) -> list[Path]:
    """Copy :func:`referenced_files` into ``out_dir`` at their relative places; returns the copies."""
    written = []
    for path, rel in referenced_files(cfg):
        dst = out_dir / rel
        if dst.exists():  # a file relight writes itself (a CLF of the same name) is not overwritten
            continue
        try:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, dst)
        except OSError as exc:
            raise WriteError(f"{dst}: cannot copy {path}: {exc.strerror or exc}") from exc
        written.append(dst)
    return written


def portability(cfg) -> list[str]:
    """Why the config, written elsewhere, would still depend on places outside its folder."""
    reasons = [f"search path entry {e!r} is outside the config's folder" for e, _ in search_dirs(cfg) if not _inside(e)]
    reasons += [f"FileTransform {src!r} is an absolute path" for src in file_sources(cfg) if os.path.isabs(src)]
    return reasons


def outside_entries_made_absolute(cfg, base) -> None:
    """Relative entries that leave the base config's folder (``../luts``) made absolute, so the written
    copy still finds them; entries inside it stay as they are (their files are copied)."""
    root = base.getWorkingDir()
    entries = list(base.getSearchPaths())
    if not root or all(_inside(e) or os.path.isabs(e) or "$" in e for e in entries):
        return
    cfg.clearSearchPaths()
    for e in entries:
        cfg.addSearchPath(e if _inside(e) or os.path.isabs(e) or "$" in e else os.path.normpath(os.path.join(root, e)))


def leading_comments(path) -> str:
    """The comment lines at the top of a config file (a licence note, a header), as written."""
    if path is None or not os.path.isfile(path):
        return ""
    lines = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lstrip().startswith("#") or (lines and not line.strip()):
                    lines.append(line.rstrip("\n"))
                elif not line.strip():
                    continue
                else:
                    break
    except OSError:
        return ""
    while lines and not lines[-1].strip():
        lines.pop()
    return "\n".join(lines) + "\n" if lines else ""


def unpack_archive(path) -> tempfile.TemporaryDirectory:
    """An ``.ocioz`` unpacked into a temporary folder (entries that would leave it are refused)."""
    tmp = tempfile.TemporaryDirectory(prefix="relight-ocioz-")
    try:
        with zipfile.ZipFile(path) as z:
            for name in z.namelist():
                norm = os.path.normpath(name)
                if os.path.isabs(name) or norm == ".." or norm.startswith(".." + os.sep):
                    raise UsageError(f"{path}: archive entry {name!r} leaves the archive")
            z.extractall(tmp.name)
    except (OSError, zipfile.BadZipFile) as exc:
        tmp.cleanup()
        raise UsageError(f"cannot read OCIO archive {path}: {exc}") from None
    except UsageError:
        tmp.cleanup()
        raise
    return tmp


def archive_config_file(folder) -> Path:
    configs = sorted(Path(folder).glob("*.ocio"))
    if not configs:
        raise UsageError(f"the OCIO archive holds no .ocio config (in {folder})")
    return configs[0]


def check_processors(cfg, *, skip_views: bool = False, skip=frozenset()) -> None:
    """Build the processor of every colour space, view transform, named transform, look and display
    view (this loads every file): a :class:`UsageError` naming the first that fails. ``skip``: what a
    missing file breaks (:func:`relight.ocio.missing.broken_by_missing`), said by the caller instead."""
    import PyOpenColorIO as ocio

    for where, t in transforms_of(cfg):
        if where not in skip:
            _build(cfg, where, lambda t=t: cfg.getProcessor(t))
    for look in cfg.getLooks():
        space = look.getProcessSpace()
        lt = ocio.LookTransform(src=space, dst=space, looks=look.getName())
        if f"look {look.getName()!r}" not in skip and f"colour space {space!r}" not in skip:
            _build(cfg, f"look {look.getName()!r}", lambda lt=lt: cfg.getProcessor(lt))
    scene = cfg.getRoleColorSpace("scene_linear") or cfg.getRoleColorSpace("default")
    if skip_views or not scene or cfg.getColorSpace(scene) is None:
        return
    for display in cfg.getDisplays():
        for view in cfg.getViews(display):
            dv = ocio.DisplayViewTransform(src=scene, display=display, view=view)
            if f"display {display!r} view {view!r}" not in skip:
                _build(cfg, f"display {display!r} view {view!r}", lambda dv=dv: cfg.getProcessor(dv))


def _build(cfg, where: str, make) -> None:
    import PyOpenColorIO as ocio

    try:
        make().getDefaultCPUProcessor()
    except (ocio.Exception, ocio.ExceptionMissingFile) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UsageError(f"{where} does not build: {first}") from None


def verify(cfg, looks, *, skip_views: bool = False, skip=frozenset()) -> None:
    """Every processor of ``cfg`` builds, and each exported look does what its plan does (to 1e-5 of
    each colour's largest channel): a file of the same name earlier on the search path would not."""
    import copy

    import numpy as np
    import PyOpenColorIO as ocio

    from .bake import apply_cpu

    check_processors(cfg, skip_views=skip_views, skip=skip)
    probe = np.array([[0.18, 0.18, 0.18], [1.0, 0.2, 0.05], [0.02, 0.6, 3.0], [40.0, 9.0, 0.5]], np.float32)
    for look in looks:
        transform = ocio.LookTransform(src=look.space, dst=look.space, looks=look.look or look.name)
        ctx = cfg.getCurrentContext()
        if look.context:
            ctx = copy.deepcopy(ctx)
            for key, value in look.context:
                ctx[key] = value
        got = apply_cpu(cfg.getProcessor(ctx, transform, ocio.TRANSFORM_DIR_FORWARD).getDefaultCPUProcessor(), probe)
        if look.matrix is not None:
            want = probe.astype(np.float64) @ look.matrix.T
        else:
            group = ocio.GroupTransform(list(copy.deepcopy(look.bake.transforms)))
            want = apply_cpu(ocio.Config.CreateRaw().getProcessor(group).getDefaultCPUProcessor(), probe)
        scale = np.abs(want).max(axis=1)
        if not (np.abs(got - want).max(axis=1) <= 1e-5 * scale + 1e-9).all():
            raise UsageError(
                f"look {look.look or look.name!r} of the written config does not apply {look.clf} (is a file of "
                "that name earlier on the config's search path?): nothing exported"
            )


def needs_newer_ocio(cfg, what: str, above: tuple, older: str) -> list[str]:
    """A warning when reading ``cfg`` (written as ``what``) needs a newer OCIO than ``above``."""
    version = (cfg.getMajorVersion(), cfg.getMinorVersion())
    needed = max(version, (2, 0))  # CLF files need OCIO 2
    if needed <= above:
        return []
    return [
        f"{what} is OCIO profile {version[0]}.{version[1]}: it needs OCIO >= {needed[0]}.{needed[1]} "
        f"(applications with an older OCIO refuse it); extend an older config for them, e.g. --config {older}"
    ]
