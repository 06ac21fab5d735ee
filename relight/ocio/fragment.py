"""A fragment: relight's looks as a piece to merge into a studio config that is not forked.

Beside the CLF files, :func:`write_fragment` writes

- ``looks.yaml``: the ``looks:`` entries to paste into the config by hand (and the search path entry
  that finds the CLFs);
- ``relight_looks.ocio``: a small config holding those looks and the colour spaces they need (their
  process spaces, the interchange spaces, a stated XYZ route);
- ``merge.ociom``: the parameters for OCIO's ``ociomergeconfigs`` (OCIO >= 2.5): the base config (the
  file or ``ocio://`` URI that was extended), this fragment as the input, the looks taken from it
  (``PreferInput``), every other section from the base, the search path the base's plus where the CLFs
  are (``clf_search_path``, default this folder).

The merge is run here once with OCIO's ``ConfigMerger`` and the merged config checked as an exported
config is (every processor, every look against its plan); nothing is written when it fails.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

from ..errors import UsageError
from .clf import write_text
from .config_files import needs_newer_ocio, verify
from .missing import broken_by_missing, missing_files

FRAGMENT_CONFIG, LOOKS_SNIPPET, MERGE_FILE = "relight_looks.ocio", "looks.yaml", "merge.ociom"


def write_fragment(export, out_dir: Path, final_dir: Path) -> list[Path]:
    import PyOpenColorIO as ocio

    base = export.base.config
    try:  # as the whole-config export refuses it (export._write_config), with the same words
        base.validate()
    except (ocio.Exception, ocio.ExceptionMissingFile) as exc:
        raise UsageError(f"the OCIO config to extend is not valid: {str(exc).splitlines()[0]}") from None
    search = export.clf_search_path or str(final_dir)
    frag = fragment_config(export, search)
    frag_text = frag.serialize()
    written = [write_text(out_dir / FRAGMENT_CONFIG, frag_text)]
    snippet = looks_section(frag_text)
    header = f"# relight looks: paste under looks: in your config and add {search!r} to its search_path\n"
    written.append(write_text(out_dir / LOOKS_SNIPPET, header + snippet))
    if not hasattr(ocio, "ConfigMerger"):
        export.warnings.append(f"no {MERGE_FILE}: this OCIO ({ocio.__version__}) has no config merging (OCIO >= 2.5)")
        merged = copy.deepcopy(export.config)
    else:
        merge_path = write_text(out_dir / MERGE_FILE, merge_parameters(export, search).serialize())
        written.append(merge_path)
        level = ocio.GetLoggingLevel()
        ocio.SetLoggingLevel(ocio.LOGGING_LEVEL_NONE)  # "not merged: already in the base" is the intent
        try:
            merger = ocio.ConfigMerger.CreateFromFile(str(merge_path)).mergeConfigs()
            merged = merger.getMergedConfig()
        except ocio.Exception as exc:
            raise UsageError(f"{MERGE_FILE} does not merge: {str(exc).splitlines()[0]}") from None
        finally:
            ocio.SetLoggingLevel(level)
    # checked where the files are now: the base's folder for its own entries, this folder for the CLFs
    merged = copy.deepcopy(merged)
    merged.setWorkingDir(base.getWorkingDir() or str(out_dir))
    merged.clearSearchPaths()
    for entry in [*base.getSearchPaths(), str(out_dir)]:
        merged.addSearchPath(
            entry if os.path.isabs(entry) or "$" in entry else os.path.join(merged.getWorkingDir(), entry)
        )
    # the merged config is checked as a whole exported one is (ociocheck's validate, every processor and
    # display view): a base the whole-config export refuses is refused here too, with the same reason
    try:
        merged.validate()
    except (ocio.Exception, ocio.ExceptionMissingFile) as exc:
        raise UsageError(f"the merged config is not valid: {str(exc).splitlines()[0]}") from None
    missing = missing_files(base)
    skip = broken_by_missing(merged) if missing else frozenset()
    verify(merged, export.looks, skip=skip)
    for m in missing:
        export.warnings.append(f"{m.line()}; the merged config names it as the base does (mount or copy it)")
    older = "ocio://studio-config-v1.0.0_aces-v1.3_ocio-v2.1"
    export.warnings.extend(needs_newer_ocio(merged, "the merged config", (2, 2), older))
    return written


def fragment_config(export, search_path: str):
    """The input config of the merge: the looks, and the colour spaces and roles they need."""
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import ACES_ROLE, XYZ_ROLE

    base = export.base.config
    frag = ocio.Config.CreateRaw()
    frag.setVersion(base.getMajorVersion(), base.getMinorVersion())
    frag.setSearchPath(search_path)
    roles = {r: base.getRoleColorSpace(r) for r in (ACES_ROLE, XYZ_ROLE, "scene_linear")}
    needed = [look.space for look in export.looks] + [base.getCanonicalName(v) for v in roles.values() if v]
    needed = list(dict.fromkeys(n for n in needed if n))
    for name in needed:
        frag.addColorSpace(copy.deepcopy(base.getColorSpace(name)))
    frag.removeColorSpace("raw") if "raw" not in needed else None
    frag.setRole("default", needed[0])
    for role, value in roles.items():
        if value:
            frag.setRole(role, base.getCanonicalName(value))
    frag.removeDisplayView("sRGB", "Raw")
    frag.addDisplayView(
        "sRGB", "Raw", "", needed[0], "", "", ""
    )  # a config needs a display; the merge keeps the base's
    for look in export.looks:
        frag.addLook(export.config.getLook(look.look or look.name))
    return frag


def merge_parameters(export, search_path: str):
    """The ``ConfigMerger`` of the merge file: base, input, strategies, the merged search path."""
    import PyOpenColorIO as ocio

    source = export.base.source
    if source is None:
        raise UsageError("a fragment needs the base config as a file or an ocio:// URI, not a Config object")
    strategy = ocio.ConfigMergingParameters
    merger = ocio.ConfigMerger.Create()
    merger.setSearchPath(".")  # the fragment config beside the merge file
    params = strategy.Create()
    if source.startswith("ocio://"):
        params.setBaseConfigName(source)
    else:
        merger.addSearchPath(os.path.dirname(source))
        params.setBaseConfigName(os.path.basename(source))
    params.setInputConfigName(FRAGMENT_CONFIG)
    params.setOutputName("relight_looks")
    params.setDefaultStrategy(strategy.STRATEGY_PREFER_BASE)
    for section in ("setFileRules", "setDisplayViews", "setViewTransforms", "setNamedTransforms"):
        getattr(params, section)(strategy.STRATEGY_BASE_ONLY)
    params.setRoles(strategy.STRATEGY_PREFER_BASE)  # a stated XYZ role is added, the base's kept
    params.setColorspaces(strategy.STRATEGY_PREFER_BASE)  # only spaces the base lacks (a stated XYZ) are added
    params.setLooks(strategy.STRATEGY_PREFER_INPUT)
    params.setAvoidDuplicates(False)
    params.setAdjustInputReferenceSpace(False)  # the fragment's spaces are the base's own
    base_paths = list(export.base.config.getSearchPaths())
    params.setSearchPath(":".join([*base_paths, search_path]))
    merger.addParams(params)
    return merger


def looks_section(config_text: str) -> str:
    """The ``looks:`` block of a serialised config (up to the next top-level key)."""
    lines, out, inside = config_text.splitlines(), [], False
    for line in lines:
        if line.startswith("looks:"):
            inside = True
        elif inside and line and not line.startswith((" ", "-")):
            break
        if inside:
            out.append(line)
    return "\n".join(out).rstrip() + "\n"
