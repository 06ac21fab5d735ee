"""``relight render`` and ``relight radiosity``: :func:`relight.scenes.figures.render` and
:func:`relight.scenes.figures.radiosity`, then the ΔE00 statistics."""

from __future__ import annotations


def _print_stats(stats: dict, reference: str = "spectral (76 samples)") -> None:
    for name, s in stats.items():
        model = s.get("model", name)
        label = name if model == name else f"{name} ({model})"
        print(f"{label:>10s} vs {reference}: dE00 mean {s['mean']:.3f}  p95 {s['p95']:.3f}  max {s['max']:.3f}")
        surfaces = s.get("surfaces") or {}
        if surfaces:
            print(" " * 11 + "per surface, mean/max: " + "; ".join(
                f"{k} {v['mean']:.2f}/{v['max']:.2f}" for k, v in surfaces.items()))  # fmt: skip


def _common(args) -> dict:
    return dict(
        scene=args.scene,
        light=args.light,
        method=args.method,
        space=args.space,
        alpha=args.alpha,
        bands=args.bands,
        tolerance=args.tolerance,
        sheet=args.sheet,
        width=args.width,
        height=args.height,
        overwrite=args.overwrite,
        quiet=args.quiet,
        verbose=args.verbose,
    )


def _wrote(args) -> None:
    if not args.quiet:
        from relight.scenes.render.sheet import progress

        progress(f"wrote {args.output}")


def cmd_render(args) -> int:
    from relight.scenes.figures import render

    _print_stats(render(args.output, light_samples=args.light_samples, **_common(args)))
    _wrote(args)
    return 0


def cmd_radiosity(args) -> int:
    from relight.scenes.figures import radiosity

    stats = radiosity(
        args.output,
        mesh=args.mesh,
        tol=args.tol,
        threshold=args.threshold,
        form_factors=args.form_factors,
        **_common(args),
    )
    _print_stats(stats)
    _wrote(args)
    return 0
