"""What to export: a :class:`Look` is a :class:`~relight.request.RelightRequest` and a look name.

Names follow OCIO's looks syntax (``, : |`` separate looks, a leading ``+``/``-`` is a direction), presets
are JSON or YAML lists of relights, and :func:`plan_look` plans a request in the config being extended:
one exact 3x3 matrix, or a per-pixel plan that only a bake (:mod:`relight.ocio.bake`) can export.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..engine import plan_request
from ..errors import NotExportable, RelightError, UsageError
from ..request import RelightRequest

_NAME_OK = re.compile(r"^[A-Za-z0-9_.][A-Za-z0-9_.\-]*$")
PRESET_KEYS = {"from", "to", "space", "method", "coefficients", "alpha", "blend", "name"}
MATRIX_METHODS = (
    "classical, bilinear, bilinear:learned, cat:*, spectral:mallett2019, spectral-fit, spectral-fit:de2000, "
    "chart-fit or auto"
)


class Look(NamedTuple):
    """One relight to export: the request, and its look name (None: :func:`default_name` of the request).

    A plain ``(request, name)`` tuple is the same thing.
    """

    request: RelightRequest
    name: str | None = None


def as_look(item) -> Look:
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


def check_name(name: str, what: str = "look name") -> str:
    """Refuse a user-given name that OCIO's looks syntax would split or read as a direction."""
    if not isinstance(name, str) or not _NAME_OK.match(name):
        raise UsageError(
            f"{what} {name!r} is not valid: use letters, digits, '_', '.' or '-', not starting with '-' or '+'"
        )
    return name


def light_text(light) -> str:
    if isinstance(light, (list, tuple, np.ndarray)):
        return ",".join(f"{float(x):g}" for x in light)
    return str(light)


def default_name(request: RelightRequest, space_name: str | None = None) -> str:
    """The look name made from a request: ``<from>_to_<to>_<method>[_<coefficients>][_alpha_..][_blend_..]_<space>``."""
    parts = [light_text(request.source), "to", light_text(request.target), request.method]
    if request.coefficients:
        parts.append(request.coefficients)
    if request.alpha is not None:
        parts.append("alpha_" + "_".join(f"{v:g}" for v in request.alpha))
    if request.blend is not None:
        parts.append(f"blend_{request.blend:g}")
    parts.append(space_name or request.space)
    return sanitise_name("_".join(parts).replace(",", "-"))


def read_table(path, what: str):
    """The data of a JSON or YAML file, or a :class:`UsageError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{what} file not found: {path}")
    try:
        text = path.read_text()
        if path.suffix.lower() == ".json":
            return json.loads(text)
        import yaml

        return yaml.safe_load(text)
    except Exception as exc:  # OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError
        raise UsageError(f"cannot read {what} {path}: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None


def load_preset(path) -> list[Look]:
    """A JSON or YAML file holding a list of relights: ``{from, to, space, method, coefficients, alpha,
    blend, name}`` each (``from`` and ``to`` required); one :class:`Look` each."""
    data = read_table(path, "preset")
    if not isinstance(data, list) or not data or not all(isinstance(d, dict) for d in data):
        raise UsageError(f"preset {path} must be a non-empty list of relights ({{from: ..., to: ...}} each)")
    return [look_from(d, f"{path} entry {i + 1}") for i, d in enumerate(data)]


def look_from(d: dict, where: str, keys=PRESET_KEYS, defaults: dict | None = None) -> Look:
    """One preset entry (a dict) as a :class:`Look`; ``defaults`` fill the fields the entry leaves out."""
    if unknown := sorted(set(d) - set(keys), key=str):
        raise UsageError(f"{where}: unknown keys {', '.join(map(str, unknown))} (known: {', '.join(sorted(keys))})")
    if d.get("from") is None or d.get("to") is None:
        raise UsageError(f"{where}: 'from' and 'to' are required")
    d = {**(defaults or {}), **{k: v for k, v in d.items() if v is not None}}
    alpha = d.get("alpha")
    if isinstance(alpha, str):
        alpha = alpha.split(",")
    if alpha is not None and (not isinstance(alpha, (list, tuple)) or len(alpha) != 3):
        raise UsageError(f"{where}: alpha must be three numbers")
    try:
        request = RelightRequest(
            light_text(d["from"]),
            light_text(d["to"]),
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


def plan_look(request: RelightRequest, cfg, *, bake: bool = False):
    """Plan ``request`` in ``cfg``; :class:`NotExportable` unless it is one matrix (or ``bake`` and a
    per-pixel plan of global lights, which a LUT can hold)."""
    if isinstance(request, tuple):  # a Look
        request = request[0]
    try:
        # auto chooses among one-matrix methods unless a LUT is baked (which holds a per-pixel relight)
        plan = plan_request(request, config=cfg, method_options=None if bake else {"matrix_only": True})
    except RelightError:
        raise
    except ValueError as exc:  # the engine's own: a bad light, space or option of this request
        raise UsageError(str(exc).splitlines()[0]) from None
    if plan.matrix is not None:
        return plan
    if plan.source.map is not None or plan.target.map is not None:
        raise NotExportable(
            "no OCIO transform can hold this relight: a per-pixel light map is not one light, and a LUT "
            "maps colours the same at every pixel; export a relight with global lights"
        )
    if not bake:
        raise NotExportable(
            f"no exact OCIO transform exists for this relight: method {plan.method} works per pixel, not one "
            f"3x3 matrix; add --bake (bake=True) for a shaped LUT with its error measured, or export a matrix "
            f"method ({MATRIX_METHODS})"
        )
    return plan


plan_matrix = plan_look  # the earlier name: a matrix plan, or NotExportable


_AUTO_CHOICE = re.compile(r"(auto chose \S+): ")  # the first words of an auto plan's description


def describe(request: RelightRequest, plan) -> str:
    """The look's description: the lights (name and rgb), the method and its options, the working space."""
    k = request.coefficients or ("computed from CMFs for the space" if plan.method == "bilinear" else None)
    parts = [
        f"relight from {plan.source.name} (rgb {fmt(plan.source.rgb)})"
        f" to {plan.target.name} (rgb {fmt(plan.target.rgb)})",
        f"method {plan.method}" + (f" ({chosen[1]})" if (chosen := _AUTO_CHOICE.match(plan.plan.description)) else ""),
    ]
    if k:
        parts.append(f"coefficients {k}")
    if request.alpha is not None:
        parts.append(f"alpha {fmt(request.alpha)}")
    if request.blend is not None:
        parts.append(f"blend {request.blend:g}")
    parts.append(f"working space {plan.space.name}")
    return "; ".join(parts) + " (generated by relight)"


def fmt(v) -> str:
    return ", ".join(f"{float(x):.6g}" for x in v)
