"""LUT files a config names but that are not there (a LUT share not mounted): which, and what they break.

OCIO loads a FileTransform's file only when a processor needs it, so a config with one missing LUT still
loads, ``relight apply`` works in every space that does not need it, and ociocheck lists every space.
:func:`missing_files` finds each missing file and every colour space, look, view transform, named
transform and display view that needs it; ``relight ocio spaces`` lists the rest and names these, and
``relight ocio export`` writes the config with them still named (as the source config has them), checks
everything else, and says what the written config still needs. The file is named as the config writes it
and where OCIO looked in the *source* config's folders, never in a staging folder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["MissingFile", "broken_by_missing", "missing_files", "missing_lines"]


@dataclass
class MissingFile:
    """A FileTransform ``src`` OCIO cannot find, the folders it searched, and what needs it."""

    src: str
    searched: list[str]
    users: list[str] = field(default_factory=list)

    def line(self) -> str:
        where = f" (searched {', '.join(self.searched)})" if self.searched else ""
        return f"missing file {self.src!r}{where}: breaks {', '.join(self.users) or 'nothing relight uses'}"


def _resolves(cfg, transform) -> bool:
    import PyOpenColorIO as ocio

    try:
        cfg.getProcessor(transform).getDefaultCPUProcessor()
    except ocio.ExceptionMissingFile:
        return False
    except ocio.Exception:  # another fault (a bad LUT): not a missing file; check_processors names it
        return True
    return True


def missing_files(cfg) -> list[MissingFile]:
    """Every FileTransform file of ``cfg`` that OCIO cannot find, with what needs it."""
    import PyOpenColorIO as ocio

    from .config_files import search_dirs, transforms_of

    found: dict[str, MissingFile] = {}
    users: dict[str, list[str]] = {}
    for where, t in transforms_of(cfg):
        if not isinstance(t, ocio.FileTransform):
            continue
        src = t.getSrc()
        if src not in found and not _resolves(cfg, t):
            found[src] = MissingFile(src, [str(folder) for _, folder in search_dirs(cfg)])
        if src in found and where not in users.setdefault(src, []):
            users[src].append(where)
    for src, missing in found.items():
        missing.users = users[src] + _views_needing(cfg, users[src])
    return list(found.values())


def _views_needing(cfg, broken: list[str]) -> list[str]:
    """The display views whose colour space, view transform or looks are among ``broken``."""
    needs = []
    for display in cfg.getDisplays():
        for view in cfg.getViews(display):
            parts = [f"colour space {cfg.getDisplayViewColorSpaceName(display, view)!r}"]
            vt = cfg.getDisplayViewTransformName(display, view)
            parts += [f"view transform {vt!r}"] if vt else []
            looks = cfg.getDisplayViewLooks(display, view)
            parts += [f"look {name.strip().lstrip('+-')!r}" for name in looks.split(",") if name.strip()]
            if any(p in broken for p in parts):
                needs.append(f"display {display!r} view {view!r}")
    return needs


def broken_by_missing(cfg) -> set[str]:
    """The ``where`` names (as :func:`relight.ocio.config_files.transforms_of` gives them, and display views)
    that a missing file breaks."""
    return {user for missing in missing_files(cfg) for user in missing.users}


def missing_lines(cfg) -> list[str]:
    """One line per missing file: the file, where OCIO looked, what it breaks."""
    return [m.line() for m in missing_files(cfg)]
