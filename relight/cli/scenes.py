"""``relight render`` and ``relight radiosity``: :func:`relight.render.render` and
:func:`relight.render.radiosity`, then the ΔE00 statistics."""

from __future__ import annotations


def _print_stats(stats: dict) -> None:
    for name, s in stats.items():
        print(f"{name:>10s} vs spectral: dE00 mean {s['mean']:.3f}  p95 {s['p95']:.3f}  max {s['max']:.3f}")


def _common(args) -> dict:
    return dict(
        scene=args.scene,
        light=args.light,
        method=args.method,
        space=args.space,
        alpha=args.alpha,
        bands=args.bands,
        sheet=args.sheet,
        width=args.width,
        height=args.height,
        overwrite=args.overwrite,
        quiet=args.quiet,
    )


def _wrote(args) -> None:
    if not args.quiet:
        from ..render.sheet import progress

        progress(f"wrote {args.output}")


def cmd_render(args) -> int:
    from ..render import render

    _print_stats(render(args.output, light_samples=args.light_samples, **_common(args)))
    _wrote(args)
    return 0


def cmd_radiosity(args) -> int:
    from ..render import radiosity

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
