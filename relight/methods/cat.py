"""``cat:bradford``, ``cat:cat02``, ``cat:cat16``: chromatic adaptation transforms (colour-science), via CIE XYZ.

A CAT adapts between real lights: it refuses a light outside the spectral locus, a cone response that is
not positive, and a cone gain beyond :data:`relight.colorimetry.guard.CONE_GAIN_LIMIT` (a tiny old
response; see :func:`relight.colorimetry.guard.check_cone_gains`). colour-science is imported when a plan
is made (``import relight`` stays light).
"""

from __future__ import annotations

from relight.colorimetry import guard

from .base import Context, Method, Plan, fmt, global_only

#: (method key, colour-science transform name), in the registry's order.
TRANSFORMS = (("bradford", "Bradford"), ("cat02", "CAT02"), ("cat16", "CAT16"))


def _checker(transform: str):
    name = f"cat:{transform.lower()}"

    def check(source, target, ctx: Context) -> tuple[str, ...]:
        import colour

        global_only(name, source, target)
        guard.check_in_locus(name, source, target, ctx.space, ctx.cmfs)
        xyz_s, xyz_t = ctx.space.rgb_to_xyz @ source.rgb, ctx.space.rgb_to_xyz @ target.rgb
        if xyz_s[1] <= 0 or xyz_t[1] <= 0:
            raise guard.UnstableRelight(f"{name}: a chromatic adaptation needs illuminants with positive luminance")
        cones = colour.adaptation.CHROMATIC_ADAPTATION_TRANSFORMS[transform]
        guard.check_cone_gains(name, cones @ xyz_s, cones @ xyz_t, xyz_s[1], xyz_t[1], source, target)
        return ()

    return check


def _cat(transform: str):
    check = _checker(transform)

    def plan(source, target, ctx: Context) -> Plan:
        import colour

        check(source, target, ctx)
        xyz_s, xyz_t = ctx.space.rgb_to_xyz @ source.rgb, ctx.space.rgb_to_xyz @ target.rgb
        cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(xyz_s, xyz_t, transform=transform)
        m = ctx.space.xyz_to_rgb @ cat @ ctx.space.rgb_to_xyz
        return Plan(f"{transform} chromatic adaptation from {fmt(source.rgb)} to {fmt(target.rgb)}", matrix=m)

    return plan


METHODS = tuple(
    Method(
        f"cat:{key}", "RGB", f"{name} chromatic adaptation (colour-science), via CIE XYZ", _cat(name), _checker(name)
    )
    for key, name in TRANSFORMS
)
BRADFORD, CAT02, CAT16 = METHODS
