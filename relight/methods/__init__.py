"""The registry of relight methods: one signature, one dispatcher.

A method takes the old and new illuminants and a :class:`Context` and returns a :class:`Plan`: a 3x3
matrix in the working space when the relight is linear, or a per-pixel function: for image-map lights,
and for the nonlinear methods (``spectral:smits1999``, ``spectral-fit:rootpoly``) with global lights too.
Names match regardless of case and punctuation (``CAT16`` = ``cat:cat16``).

The list is written out here, in order: each family module (:mod:`~relight.methods.classical`,
:mod:`~relight.methods.bilinear`, :mod:`~relight.methods.learned_bilinear`, :mod:`~relight.methods.cat`,
:mod:`~relight.methods.learned`, :mod:`~relight.methods.spectral`, :mod:`~relight.methods.rootpoly`,
:mod:`~relight.methods.auto`, :mod:`~relight.methods.chart`) defines its :class:`Method` objects and
imports only its siblings and the core (:mod:`~relight.methods.training` holds the protocol's training
spectra; the learned methods' fits also read :mod:`relight.colorimetry.spaces`); none registers itself, and none
imports this module.
"""

from __future__ import annotations

from relight.maths.coefficients import canonical_key

from . import auto, bilinear, cat, chart, classical, learned, learned_bilinear, rootpoly, spectral
from .base import CACHE_SIZE, LRU, Context, Method, Plan, fmt
from .bilinear import coefficients_for

_BEFORE_AUTO: tuple[Method, ...] = (
    classical.CLASSICAL,
    bilinear.BILINEAR,
    learned_bilinear.LEARNED_BILINEAR,
    cat.BRADFORD,
    cat.CAT02,
    cat.CAT16,
    learned.LEARNED,
    spectral.SMITS1999,
    spectral.MALLETT2019,
    spectral.SPECTRAL_FIT,
    spectral.SPECTRAL_FIT_DE2000,
    rootpoly.ROOTPOLY,
)
#: Every method, in the order :func:`methods` lists them; ``auto`` chooses among the ones before it. The
#: chart fits come last: they need the plate's chart (the request's ``chart``), which auto never has.
ALL: tuple[Method, ...] = (*_BEFORE_AUTO, auto.make_method(_BEFORE_AUTO), *chart.METHODS)

#: Canonical name -> method.
METHODS: dict[str, Method] = {canonical_key(m.name): m for m in ALL}


def get(name: str) -> Method:
    """The method called ``name``; a clear error lists the others."""
    key = canonical_key(name)
    method = METHODS.get(key) or METHODS.get("cat" + key)  # "CAT16" names cat:cat16
    if method is None:
        raise ValueError(f"unknown method {name!r}; choose one of: {', '.join(m.name for m in METHODS.values())}")
    return method


def methods() -> list[Method]:
    """Every method, in the registry's order."""
    return list(METHODS.values())


__all__ = [
    "ALL",
    "CACHE_SIZE",
    "LRU",
    "METHODS",
    "Context",
    "Method",
    "Plan",
    "coefficients_for",
    "fmt",
    "get",
    "methods",
]
