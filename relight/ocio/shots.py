"""Per-shot relights: one Look whose CLF is chosen by the context variable ``SHOT``.

``relight ocio shots shots.csv -o DIR`` reads a table of shot -> lights (CSV with a header ``shot,from,
to[,method,coefficients,alpha,blend]``, or YAML: a mapping ``sh010: {from: D65, to: A}`` or a list of
``{shot: sh010, from: ..., to: ...}``) and writes ``shots/<shot>_relight.clf`` for each (and its ACES
LMT), ``shots/default_relight.clf`` (the identity, unless the table has a ``default`` shot), and a
config with ``environment: {SHOT: default}``, ``shots`` on its search path and one Look
(``shot_relight``) on ``${SHOT}_relight.clf``: ``SHOT=sh010 oiiotool --ociolook ... shot_relight``, or
a host application setting the context variable per shot. Every shot shares the look's working space.
"""

from __future__ import annotations

import csv
from pathlib import Path

from ..errors import UsageError
from ..request import RelightRequest
from .looks import Look, check_name, look_from, read_table

SHOT_VARIABLE = "SHOT"
SHOTS_DIR = "shots"
LOOK_NAME = "shot_relight"
DEFAULT_SHOT = "default"
SHOT_KEYS = {"shot", "from", "to", "method", "coefficients", "alpha", "blend"}


def load_shots(path, **defaults) -> list[tuple[str, Look]]:
    """``(shot, Look)`` for each row of a CSV or YAML shot table; ``defaults`` (space, method...) fill
    what a row leaves out."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        rows = _csv_rows(path)
    else:
        data = read_table(path, "shot table")
        if isinstance(data, dict):
            rows = [{"shot": k, **(v if isinstance(v, dict) else {"_": v})} for k, v in data.items()]
        elif isinstance(data, list) and all(isinstance(d, dict) for d in data):
            rows = data
        else:
            raise UsageError(f"shot table {path} must map shots to {{from, to}} or list {{shot, from, to}}")
    if not rows:
        raise UsageError(f"shot table {path} has no shots")
    shots, seen = [], set()
    for i, row in enumerate(rows):
        where = f"{path} row {i + 1}"
        shot = str(row.get("shot", "")).strip()
        check_name(shot, what=f"{where}: shot name")
        if shot in seen:
            raise UsageError(f"{where}: shot {shot!r} is listed twice")
        seen.add(shot)
        fields = {k: v for k, v in row.items() if k != "shot" and v not in (None, "")}
        shots.append((shot, look_from(fields, where, keys=SHOT_KEYS - {"shot"}, defaults=defaults)))
    return shots


def _csv_rows(path: Path) -> list[dict]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f, skipinitialspace=True)
            rows, header = list(reader), reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UsageError(f"cannot read shot table {path}: {exc}") from None
    if not {"shot", "from", "to"} <= set(header) or any(None in row for row in rows):
        raise UsageError(f"shot table {path}: the header must be shot,from,to[,method,coefficients,alpha,blend]")
    return rows


def build_shots(shots, *, config=None, space=None, look_name: str = LOOK_NAME, files=True, **options):
    """An :class:`~relight.ocio.export.Export` of the per-shot look (see the module doc)."""
    import PyOpenColorIO as ocio

    from .export import build

    spaces = {look.request.space for _, look in shots}
    if space is not None:
        spaces = {space}
    if len(spaces) != 1:
        raise UsageError(f"every shot must share the look's working space (got {', '.join(sorted(spaces))})")
    space = spaces.pop()
    check_name(look_name)
    looks = [Look(_with_space(look.request, space), f"{shot}_relight") for shot, look in shots]
    if all(shot != DEFAULT_SHOT for shot, _ in shots):  # the identity when no shot is set
        looks.append(Look(RelightRequest("1,1,1", "1,1,1", space=space, method="classical"), "default_relight"))
    ex = build(looks, config=config, files=files, **options)
    cfg = ex.config
    # the per-shot files, not one look each: one look on ${SHOT}_relight.clf
    cfg.clearLooks()
    for lk in ex.base.config.getLooks():
        cfg.addLook(lk)
    if cfg.getLook(look_name) is not None:
        raise UsageError(f"look {look_name!r} exists in the config: give --name another")
    renamed = {}
    for i, look in enumerate(ex.looks):
        clf = f"{SHOTS_DIR}/{look.clf}"
        renamed[look.clf], renamed[look.lmt_clf] = clf, f"{SHOTS_DIR}/{look.lmt_clf}"
        shot = look.name.removesuffix("_relight")
        ex.looks[i] = _replace(
            look, clf=clf, lmt_clf=renamed[look.lmt_clf], look=look_name, context=((SHOT_VARIABLE, shot),)
        )
    ex.groups = {renamed.get(k, k): g for k, g in ex.groups.items()}
    _declare_environment(cfg, ex.base.config)
    cfg.addSearchPath(SHOTS_DIR)
    transform = ocio.FileTransform(src="${SHOT}_relight.clf", interpolation=ocio.INTERP_LINEAR)
    if any(look.bake is not None for look in ex.looks):
        transform.setInterpolation(ocio.INTERP_TETRAHEDRAL)
    text = f"the relight of the shot named by the context variable {SHOT_VARIABLE} ({SHOTS_DIR}/${{SHOT}}_relight.clf)"
    cfg.addLook(ocio.Look(name=look_name, processSpace=ex.looks[0].space, transform=transform, description=text))
    return ex


def _with_space(request: RelightRequest, space: str) -> RelightRequest:
    import dataclasses

    return dataclasses.replace(request, space=space)


def _replace(exported, **changes):
    import dataclasses

    return dataclasses.replace(exported, **changes)


def _declare_environment(cfg, base) -> None:
    """``SHOT: default`` in the environment; when the base had no environment section, the variables
    it uses are declared too (a declared environment is the only one OCIO then reads)."""
    import re

    from .config_files import file_sources

    if not list(base.getEnvironmentVarNames()):
        used = " ".join([*base.getSearchPaths(), *file_sources(base)])
        for name in sorted(set(re.findall(r"\$\{?(\w+)\}?", used)) - {SHOT_VARIABLE}):
            cfg.addEnvironmentVar(name, "")
    cfg.addEnvironmentVar(SHOT_VARIABLE, DEFAULT_SHOT)
