"""An independent check of relight's spectral references: the same Cornell box (geometry, camera, measured
reflectances and luminaire) rendered by Mitsuba 3's ``scalar_spectral`` variant, compared per surface.

    pip install 'relight[mitsuba]'       # mitsuba >= 3.5; not a test dependency
    python benchmarks/validate_mitsuba.py [--size 128] [--spp 256] [--lights white,cyan,cornell]

- direct light: Mitsuba's ``direct`` integrator against relight's direct renderer (76 samples);
- global illumination: Mitsuba's ``path`` integrator (max depth 64) against relight's radiosity
  reference (76 samples, hemicube form factors, the default mesh of `relight radiosity cornell`).

Both render XYZ (Mitsuba's film in ``xyz``; relight's RGB through its exact RGB -> XYZ), at the same
exposure: relight's units have D65 at Y = 1, Mitsuba's a constant spectrum at Y = 1, so Mitsuba's image is
divided by its Y of relight's D65. Per surface, the mean XYZ over the pixels that show it (away from its
edges, where the two rasterisations differ) is turned into CIELAB with the D65 white at the 99th
percentile luminance of relight's image, and the two means are compared by ΔE00. Monte Carlo noise
averages out in the means; the printed "noise" is the ΔE00 between the means of two halves of the
Mitsuba samples (an estimate of what the comparison cannot resolve).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from relight.scenes import figures
from relight.scenes.radiosity import study
from relight.scenes.render import direct, scene, spectra
from relight.scenes.render import representations as reps


def spectrum(values) -> dict:
    """A Mitsuba irregular spectrum on relight's grid (zero outside 400-700 nm, where relight integrates)."""
    return {"type": "spectrum", "value": [(float(w), float(v)) for w, v in zip(spectra.GRID, values, strict=True)]}


def rectangle(quad, bsdf: dict, emitter: dict | None = None) -> dict:
    """A quad as Mitsuba's rectangle ([-1, 1]² in z = 0, normal +z) mapped onto its parallelogram."""
    import mitsuba as mi

    p0, p1, _, p3 = quad.corners
    u, v = (p1 - p0) / 2, (p3 - p0) / 2
    n = np.cross(u, v)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n / np.linalg.norm(n), p0 + u + v
    shape = {"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist()), "bsdf": bsdf}
    if emitter:
        shape["emitter"] = emitter
    return shape


def mitsuba_scene(sc, light: str, size: int, integrator: dict) -> dict:
    import mitsuba as mi

    cam = sc.camera
    out = {
        "type": "scene",
        "integrator": integrator,
        "sensor": {
            "type": "perspective",
            "fov": cam.fov_deg,
            "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(origin=cam.eye, target=cam.target, up=cam.up),
            "film": {
                "type": "hdrfilm",
                "width": size,
                "height": size,
                "pixel_format": "xyz",
                "rfilter": {"type": "box"},
            },
            "sampler": {"type": "independent"},
        },
    }
    spd = spectra.light_spd(light)
    for i, q in enumerate(sc.quads):
        if not q.visible:
            continue  # the open front: rays that leave the box are lost, as in the black sink
        bsdf = {"type": "diffuse", "reflectance": spectrum(spectra.reflectance(q.material))}
        emitter = {"type": "area", "radiance": spectrum(q.emission * spd)} if q.emission > 0 else None
        out[f"quad{i}"] = rectangle(q, bsdf, emitter)
    return out


def render_mitsuba(sc, light, size, spp, integrator, seed=0) -> np.ndarray:
    import mitsuba as mi

    scene_ = mi.load_dict(mitsuba_scene(sc, light, size, integrator))
    img = np.array(mi.render(scene_, spp=spp, seed=seed))
    return img[..., :3]


def mitsuba_units() -> float:
    """Mitsuba's Y of relight's D65 (Y = ∫ S ȳ / ∫ ȳ, continuous): what relight's Y = 1 is there."""
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    d65 = spectra.light_spd("white")
    fine = np.arange(400.0, 700.01, 0.25)
    y_fine = np.interp(fine, cmfs.wavelengths, cmfs.values[:, 1])
    integral_y = np.trapezoid(cmfs.values[:, 1], cmfs.wavelengths)
    return float(np.trapezoid(np.interp(fine, spectra.GRID, d65) * y_fine, fine) / integral_y)


def interior(surface: np.ndarray, index: int) -> np.ndarray:
    """Pixels of ``index`` whose 8 neighbours show the same surface."""
    at = surface == index
    keep = at.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            keep &= np.roll(np.roll(at, dy, axis=0), dx, axis=1)
    return keep


def faces(sc):
    """The scene with one surface per quad ("tall block #3"), so that pixel masks can keep to the interior
    of each face: a block's top seen at grazing incidence is a strip of a pixel or two, where a pixel
    centre (relight's rasteriser) and a pixel's area (Mitsuba's box filter) do not see the same thing."""
    import dataclasses

    quads = tuple(dataclasses.replace(q, surface=f"{q.surface} #{i}") for i, q in enumerate(sc.quads))
    return dataclasses.replace(sc, quads=quads)


def face_masks(frame, sc, face_sc, base) -> dict:
    """{surface: pixels inside its faces, away from every face's edge, within ``base``}."""
    out = {}
    for j, name in enumerate(face_sc.surfaces):
        at = interior(frame["surface"], j) & base
        key = name.rsplit(" #", 1)[0]
        out[key] = out.get(key, np.zeros_like(at)) | at
    return {k: out[k] for k in sc.surfaces if k in out}


def compare(xyz_relight, xyz_mitsuba_halves, masks: dict, lit) -> dict:
    """{surface: (ΔE00 of the means, relight Y / Mitsuba Y, noise ΔE00 between the two Mitsuba halves)}."""
    import colour

    mi_xyz = (xyz_mitsuba_halves[0] + xyz_mitsuba_halves[1]) / 2
    white = spectra.colorimetry().xyz(np.ones(3))
    white_y = float(np.percentile(xyz_relight[lit][:, 1], 99))
    xy = white[:2] / white.sum()

    def lab(x):
        return colour.XYZ_to_Lab(x / white_y, xy)

    out = {}
    for name, at in masks.items():
        if at.sum() < 20:
            continue
        a, b = xyz_relight[at].mean(axis=0), mi_xyz[at].mean(axis=0)
        h0, h1 = (h[at].mean(axis=0) for h in xyz_mitsuba_halves)
        out[name] = (float(colour.delta_E(lab(a), lab(b), method="CIE 2000")), float(a[1] / b[1]),
                     float(colour.delta_E(lab(h0), lab(h1), method="CIE 2000")))  # fmt: skip
    return out


def table(result: dict) -> None:
    print("| surface | ΔE00 | Y relight / Mitsuba | Mitsuba noise ΔE00 |\n|---|---:|---:|---:|")
    for name, (de, ratio, noise) in result.items():
        print(f"| {name} | {de:.2f} | {ratio:.3f} | {noise:.2f} |")


def main() -> None:
    import mitsuba as mi

    mi.set_variant("scalar_spectral")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--spp", type=int, default=256, help="samples per pixel of each of the two Mitsuba halves")
    p.add_argument("--lights", default="white,cyan,cornell")
    p.add_argument("--gi-spp", type=int, default=256)
    args = p.parse_args()
    sc = scene.cornell()
    face_sc = faces(sc)
    cm = spectra.colorimetry()
    scale = 1.0 / mitsuba_units()
    print(
        f"Mitsuba {mi.__version__} ({mi.variant()}); {args.size}x{args.size}; "
        f"relight units: Mitsuba Y / {1 / scale:.4f}"
    )
    size = (args.size, args.size)
    for light in args.lights.split(","):
        sp = reps.scene_spectra(sc, light)
        frame = direct.render(sc, {"full": reps.full(sp)}, size=size, light_samples=8)["full"]
        ids = direct.render(face_sc, {"c": reps.classical(reps.scene_spectra(face_sc, light))}, size=size)["c"]
        t = time.perf_counter()
        integ = {"type": "direct", "emitter_samples": 4, "bsdf_samples": 0}
        halves = [render_mitsuba(sc, light, args.size, args.spp, integ, seed) * scale for seed in (1, 2)]
        t_direct = time.perf_counter() - t
        lit = direct.lit(frame)
        result = compare(cm.xyz(frame["rgb"]), halves, face_masks(ids, sc, face_sc, lit), lit)
        print(f"\n## {light}: direct light (relight direct renderer, 76 samples, 8x8 shadow rays) vs Mitsuba "
              f"direct ({2 * args.spp} spp, {t_direct:.0f} s); lit pixels inside each face")  # fmt: skip
        table(result)

        setup = study.Setup("cornell", light=light, space="lin_rec709")
        B, _ = study.full_solution(setup)
        image = figures.patch_image(setup, B, size)
        t = time.perf_counter()
        integ = {"type": "path", "max_depth": 64, "rr_depth": 64}
        halves = [render_mitsuba(sc, light, args.size, args.gi_spp, integ, seed) * scale for seed in (3, 4)]
        t_gi = time.perf_counter() - t
        seen = (frame["material"] >= 0) & (frame["emission"] == 0)
        result = compare(cm.xyz(image), halves, face_masks(ids, sc, face_sc, seen), seen)
        print(f"\n## {light}: global illumination (relight radiosity reference, {len(setup.patches)} patches, 76 "
              f"samples) vs Mitsuba path tracing ({2 * args.gi_spp} spp, {t_gi:.0f} s); inside each face")  # fmt: skip
        table(result)


if __name__ == "__main__":
    main()
