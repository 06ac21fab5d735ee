"""The caches a long-lived worker fills per light pair or per space stay bounded, however many it is sent."""

import itertools

import numpy as np

import relight
from relight.colorimetry.spaces import WorkingSpace
from relight.methods import CACHE_SIZE, LRU, Context, auto, bilinear, spectral

CACHES = {
    "spectral-fit matrices (spectral.FITS)": spectral.FITS,
    "auto decisions (auto.DECISIONS)": auto.DECISIONS,
    "coefficients per space (bilinear.COMPUTED)": bilinear.COMPUTED,
}


def test_method_caches_stay_bounded_after_500_light_pairs():
    for cache in CACHES.values():
        cache.clear()
    # 400 distinct pairs of CCT lights (SPDs known): auto evaluates every candidate, spectral-fit among them
    ccts = [f"{k}K" for k in range(2000, 9100, 100)]
    spectral_pairs = list(itertools.islice(itertools.permutations(ccts, 2), 0, None, 12))[:400]
    first = relight.plan_relight(*spectral_pairs[0], method="spectral-fit").matrix
    for i, (source, target) in enumerate(spectral_pairs):
        relight.plan_relight(source, target, method="auto" if i % 2 else "spectral-fit")
    # 100 distinct RGB pairs (no SPD): the RGB methods and auto's rule
    for i, method in zip(range(100), itertools.cycle(("classical", "bilinear", "cat:bradford", "auto")), strict=False):
        relight.plan_relight((0.4, 0.9, 1.0 - i / 200), (1.0, 0.9, 0.1 + i / 200), method=method)
    assert len(set(spectral_pairs)) == 400
    # coefficients are cached per working space: more spaces than the bound
    ws = relight.working_space("lin_rec709")
    for i in range(CACHE_SIZE + 16):
        space = WorkingSpace(f"lin_rec709 x {1 + i / 1000:g}", (), ws.rgb_to_xyz * (1 + i / 1000), ws.config_name)
        bilinear.coefficients_for(Context(space))

    for name, cache in CACHES.items():
        info = cache.cache_info()
        assert info.maxsize == CACHE_SIZE, name
        assert info.misses > info.maxsize, f"{name}: the test did not go past the bound ({info})"
        assert info.currsize <= info.maxsize, f"{name} grew past its bound: {info}"
    # an evicted pair is computed again, to the same matrix
    np.testing.assert_array_equal(relight.plan_relight(*spectral_pairs[0], method="spectral-fit").matrix, first)


def test_lru_keeps_the_most_recently_used():
    cache, computed = LRU(3), []

    def value(k):
        computed.append(k)
        return k * 10

    for k in (1, 2, 3, 1, 4):  # 1 is used again before 4 arrives: 2, the least recent, goes
        assert cache.get(k, lambda k=k: value(k)) == k * 10
    assert computed == [1, 2, 3, 4]
    assert (1 in cache, 2 in cache, 3 in cache, 4 in cache) == (True, False, True, True)
    assert cache.cache_info() == (1, 4, 3, 3)
    cache.clear()
    assert len(cache) == 0 and cache.cache_info().currsize == 0
