"""The layer policy: which channel triples of a part are colour to relight, and which are data to copy.

A *layer* is a triple ``R, G, B`` (or ``<prefix>.R/G/B``) that :func:`relight.files.metadata.colour_channel_groups`
finds; every other channel (alpha, ``Z``, ``N.x``, an id) is never touched. Each layer is decided from the
file itself, the first rule that applies winning:

1. ``--layers PATTERNS``: exactly the layers that match are relit, whatever else the file says;
2. ``--skip-layers PATTERNS``: the layers that match are data;
3. the part's ``colorInteropID`` is ``"data"`` (the Color Interop Forum's tag for non-colour parts): data;
4. a Cryptomatte layer, named by the part's ``cryptomatte/<key>/name`` attribute (``CryptoObject`` and
   its ranks ``CryptoObject00``, ``CryptoObject01``, ...): data;
5. a layer named by a data convention (position ``P``, normals ``N``, depth ``Z``, motion vectors,
   ``uv``/``st``, object and material ids, ``crypto*``; see :data:`DATA_NAMES`): data;
6. otherwise colour.

Patterns are shell globs (``fnmatch``, case-sensitive as EXR names are), matched against the layer's
name (its prefix without the dot, ``rgba`` for the unprefixed ``R, G, B``) and against its part's
``name``, so ``--skip-layers 'crypto*,P'`` or ``--layers rgba,diffuse`` read as they do in a compositor.

Pure functions of an :class:`OpenImageIO.ImageSpec`; nothing is read here.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass

from relight.files.metadata import channel_formats, colour_channel_groups

__all__ = [
    "BASE_LAYER",
    "DATA_NAMES",
    "Layer",
    "copied_channels",
    "cryptomatte_names",
    "decide",
    "describe",
]

#: The name of the unprefixed R, G, B layer (Nuke's name for it).
BASE_LAYER = "rgba"

#: Layer names (lower case, without ``_`` or ``-``) that hold data by convention, with what they are.
DATA_NAMES = {
    **dict.fromkeys(("p", "pref", "pworld", "pw", "pobj", "pobject", "position", "worldposition"), "position"),
    **dict.fromkeys(("n", "ng", "nn", "nworld", "nw", "normal", "normals", "worldnormal"), "normals"),
    **dict.fromkeys(("z", "depth", "zdepth"), "depth"),
    **dict.fromkeys(
        ("motion", "motionvector", "motionvectors", "mv", "velocity", "vel", "vector", "forward", "backward"),
        "motion vectors",
    ),
    **dict.fromkeys(("uv", "st", "uvw"), "texture coordinates"),
    **dict.fromkeys(("id", "objectid", "materialid", "matid", "instanceid", "elementid"), "ids"),
}
_DATA_PREFIXES = {"crypto": "Cryptomatte ids"}  # a name starting so is data (crypto_object, CryptoMaterial00)


@dataclass(frozen=True)
class Layer:
    """One R, G, B triple of a part and the policy's decision about it."""

    name: str  # the prefix without its dot, or BASE_LAYER
    channels: tuple[int, int, int]  # indices of R, G, B in the part's channels
    relit: bool
    reason: str  # one short clause: why


def cryptomatte_names(spec) -> dict[str, str]:
    """The Cryptomatte layers a part declares: ``{name: attribute}``, from ``cryptomatte/<key>/name``."""
    found = {}
    for attribute in spec.extra_attribs:
        parts = attribute.name.split("/")
        if len(parts) == 3 and parts[0] == "cryptomatte" and parts[2] == "name" and isinstance(attribute.value, str):
            found[attribute.value] = attribute.name
    return found


def _convention(name: str) -> str | None:
    """What a layer name says it holds, when it is a data name; the last component counts (``utility.P``)."""
    key = re.sub(r"[_\-]", "", name.rpartition(".")[2]).lower()
    if key in DATA_NAMES:
        return DATA_NAMES[key]
    return next((what for prefix, what in _DATA_PREFIXES.items() if key.startswith(prefix)), None)


def _matches(patterns, *names) -> str | None:
    return next((p for p in patterns for n in names if n and fnmatch.fnmatchcase(n, p)), None)


def decide(spec, *, only=None, skip=()) -> list[Layer]:
    """Every R, G, B layer of ``spec`` with the decision of the policy (see the module docstring).

    ``only``: patterns of ``--layers`` (None: not given); ``skip``: patterns of ``--skip-layers``.
    32-bit integer channels are never colour (they are not layers here at all).

    Examples
    --------
    >>> import OpenImageIO as oiio
    >>> spec = oiio.ImageSpec(4, 4, 9, "half")
    >>> spec.channelnames = ("R", "G", "B", "A", "P.R", "P.G", "P.B", "diffuse.R", "diffuse.G")
    >>> [(layer.name, layer.relit, layer.reason) for layer in decide(spec)]
    [('rgba', True, 'colour'), ('P', False, 'data: the name says position')]
    """
    part = str(spec.getattribute("name") or "")
    interop = spec.getattribute("colorInteropID")
    crypto = cryptomatte_names(spec)
    layers = []
    for prefix, channels in colour_channel_groups(spec):
        name = prefix[:-1] if prefix else BASE_LAYER
        relit, reason = True, "colour"
        if only is not None:
            pattern = _matches(only, name, part)
            relit, reason = (True, f"--layers {pattern}") if pattern else (False, "data: not in --layers")
        elif pattern := _matches(skip, name, part):
            relit, reason = False, f"data: --skip-layers {pattern}"
        elif interop == "data":
            relit, reason = False, "data: the part's colorInteropID is 'data'"
        elif owner := next((c for c in crypto if re.fullmatch(re.escape(c) + r"(\d\d)?", name)), None):
            relit, reason = False, f"data: Cryptomatte {owner!r} ({crypto[owner]})"
        elif what := _convention(name):
            relit, reason = False, f"data: the name says {what}"
        layers.append(Layer(name, tuple(channels), relit, reason))
    return layers


def copied_channels(spec, layers: list[Layer]) -> list[str]:
    """The channel names no relit layer holds: what is copied bit for bit."""
    relit = {i for layer in layers if layer.relit for i in layer.channels}
    return [n for i, n in enumerate(spec.channelnames) if i not in relit]


def describe(spec, layers: list[Layer]) -> list[str]:
    """Lines for ``relight info``: each layer's decision and why, then the channels of no layer (copied)."""
    lines = [f"{layer.name}: {'relit' if layer.relit else 'copied'} ({layer.reason})" for layer in layers]
    formats = channel_formats(spec)
    in_layers = {i for layer in layers for i in layer.channels}
    rest = [f"{n} ({formats[i]})" for i, n in enumerate(spec.channelnames) if i not in in_layers]
    if rest:
        lines.append(f"other channels, copied bit for bit: {', '.join(rest)}")
    return lines
