"""OCIO export of planned relights, and the import side (a config's working spaces).

What to export is a list of :class:`Look`: a :class:`relight.request.RelightRequest` and a look name.
:func:`export` writes CLF files, ACES LMTs (with an AMF snippet each) and, by ``mode``, the extended
config made self-contained, a fragment to merge with ``ociomergeconfigs``, or the CLFs alone
(:mod:`relight.ocio.export`); :func:`build_shots` makes one Look chosen per shot by ``$SHOT``
(:mod:`relight.ocio.shots`); per-pixel methods are baked into LUTs on request (:mod:`relight.ocio.bake`);
:func:`spaces_report` is the import side (:mod:`relight.ocio.report`). See docs/ocio.md.
"""

from __future__ import annotations

from .bake import Bake
from .clf import CLF_FORMAT, FLAVOURS, aces_transform_id, amf_look_transform, clf_text, matrix_group
from .export import (
    ACES,
    ARCHIVE_FILE,
    BASE_CONFIG,
    CONFIG_FILE,
    MODES,
    Export,
    ExportedLook,
    base_config,
    build,
    export,
    export_target,
    finish,
    version_warnings,
    write,
    write_clf,
)
from .fragment import FRAGMENT_CONFIG, LOOKS_SNIPPET, MERGE_FILE
from .looks import Look, check_name, default_name, describe, load_preset, plan_look, plan_matrix, sanitise_name
from .report import NoWorkingSpace, spaces_report
from .shots import LOOK_NAME, SHOT_VARIABLE, SHOTS_DIR, build_shots, load_shots

__all__ = [
    "ACES",
    "ARCHIVE_FILE",
    "BASE_CONFIG",
    "CLF_FORMAT",
    "CONFIG_FILE",
    "FLAVOURS",
    "FRAGMENT_CONFIG",
    "LOOKS_SNIPPET",
    "LOOK_NAME",
    "MERGE_FILE",
    "MODES",
    "SHOTS_DIR",
    "SHOT_VARIABLE",
    "Bake",
    "Export",
    "ExportedLook",
    "Look",
    "NoWorkingSpace",
    "aces_transform_id",
    "amf_look_transform",
    "base_config",
    "build",
    "build_shots",
    "check_name",
    "clf_text",
    "default_name",
    "describe",
    "export",
    "export_target",
    "finish",
    "load_preset",
    "load_shots",
    "matrix_group",
    "plan_look",
    "plan_matrix",
    "sanitise_name",
    "spaces_report",
    "version_warnings",
    "write",
    "write_clf",
]
