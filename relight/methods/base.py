"""What every relight method shares: the :class:`Context` it is given, the :class:`Plan` it returns, the
:class:`Method` record, and a small bounded cache (:class:`LRU`) for what a method computes per light
pair or per space. A leaf: it imports nothing of relight at run time.

A method takes the old and new illuminants and a :class:`Context` and returns a :class:`Plan`: a 3x3
matrix in the working space when the relight is linear (every method here, for global lights), or a
per-pixel function when the lights are image maps.
"""

from __future__ import annotations

import threading
from collections import OrderedDict, namedtuple
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from relight.maths.coefficients import Coefficients

#: Entries each method cache keeps (coefficients per space, fits and auto's decisions per light pair):
#: the least recently used goes first, so a long-lived worker stays bounded whatever lights it is sent.
CACHE_SIZE = 64

#: What :meth:`LRU.cache_info` answers: the fields of ``functools.lru_cache``'s.
CacheInfo = namedtuple("CacheInfo", "hits misses maxsize currsize")


@dataclass(frozen=True)
class Context:
    """What a method may use besides the two lights."""

    space: object  # relight.colorimetry.spaces.WorkingSpace
    coefficients: Coefficients | None = None  # for bilinear; computed for the space when None
    threshold: float = 1e-3  # conditioning below which ⊘ is regularised
    cmfs: str = "CIE 1931 2 Degree Standard Observer"
    options: dict = field(default_factory=dict)
    chart: object = None  # the plate's measured chart (relight.methods.chart.Chart), for chart-fit


@dataclass(frozen=True, eq=False)
class Plan:
    """How to relight: ``matrix`` (3x3, working space) for global lights, else ``per_pixel(c, s, t)``."""

    description: str
    matrix: np.ndarray | None = None
    per_pixel: Callable | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Method:
    name: str
    needs: str  # "RGB", "SPDs" or "chart" (the plate's measured chart, Context.chart)
    summary: str
    plan: Callable  # (source: Illuminant, target: Illuminant, ctx: Context) -> Plan
    #: The method's own cheap test of the lights (r,g,b only; a plan runs it too): (source, target, ctx) ->
    #: warnings, or an UnstableRelight. RelightRequest.checked runs it before any file is read.
    check: Callable | None = None


class LRU:
    """A bounded least-recently-used cache for values computed from objects that are not hashable.

    ``functools.lru_cache`` keys on a function's arguments; a method's inputs (lights, working spaces)
    are not hashable, so the caller derives a hashable ``key`` and passes the computation:
    ``cache.get(key, compute)``. ``cache_info()`` answers as ``lru_cache``'s does.

    >>> cache = LRU(2)
    >>> [cache.get(k, lambda k=k: k * 10) for k in (1, 2, 1, 3)]
    [10, 20, 10, 30]
    >>> cache.cache_info()
    CacheInfo(hits=1, misses=3, maxsize=2, currsize=2)
    >>> 2 in cache, 1 in cache
    (False, True)
    """

    def __init__(self, maxsize: int = CACHE_SIZE):
        if maxsize < 1:
            raise ValueError(f"an LRU cache holds at least one entry, got maxsize {maxsize}")
        self.maxsize = maxsize
        self._data: OrderedDict = OrderedDict()
        self._lock = threading.Lock()
        self._hits = self._misses = 0

    def get(self, key: Hashable, compute: Callable[[], object]):
        """The value cached for ``key``, else ``compute()``, cached (the oldest entry dropped past the bound)."""
        with self._lock:
            if key in self._data:
                self._hits += 1
                self._data.move_to_end(key)
                return self._data[key]
            self._misses += 1
        value = compute()  # outside the lock: two threads may compute the same value, as with lru_cache
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)
        return value

    def __contains__(self, key) -> bool:
        return key in self._data

    def __len__(self) -> int:
        return len(self._data)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self._hits = self._misses = 0

    def cache_info(self) -> CacheInfo:
        return CacheInfo(self._hits, self._misses, self.maxsize, len(self._data))


def fmt(v) -> str:
    """A colour as ``(0.4, 0.9, 1)``: four significant digits per channel."""
    return "(" + ", ".join(f"{x:.4g}" for x in np.asarray(v, float)) + ")"


def is_map(light) -> bool:
    """Whether a light is a per-pixel image map."""
    return getattr(light, "map", None) is not None


def rgb_or_map(light):
    """A light's per-pixel map when it has one, else its RGB."""
    return light.map if is_map(light) else light.rgb


def global_only(name: str, *lights) -> None:
    """Refuse per-pixel light maps for a method that needs global illuminants."""
    if any(is_map(light) for light in lights):
        raise ValueError(f"method {name} needs global illuminants; per-pixel maps work with classical and bilinear")
