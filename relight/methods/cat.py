"""``cat:bradford``, ``cat:cat02``, ``cat:cat16``: chromatic adaptation transforms (colour-science), via CIE XYZ.

colour-science is imported when a plan is made (``import relight`` stays light).
"""

from __future__ import annotations

from .base import Context, Method, Plan, fmt, global_only

#: (method key, colour-science transform name), in the registry's order.
TRANSFORMS = (("bradford", "Bradford"), ("cat02", "CAT02"), ("cat16", "CAT16"))


def _cat(transform: str):
    def plan(source, target, ctx: Context) -> Plan:
        import colour

        global_only(f"cat:{transform.lower()}", source, target)
        xyz_s, xyz_t = ctx.space.rgb_to_xyz @ source.rgb, ctx.space.rgb_to_xyz @ target.rgb
        if xyz_s[1] <= 0 or xyz_t[1] <= 0:
            raise ValueError("a chromatic adaptation needs illuminants with positive luminance")
        cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(xyz_s, xyz_t, transform=transform)
        m = ctx.space.xyz_to_rgb @ cat @ ctx.space.rgb_to_xyz
        return Plan(f"{transform} chromatic adaptation from {fmt(source.rgb)} to {fmt(target.rgb)}", matrix=m)

    return plan


METHODS = tuple(
    Method(f"cat:{key}", "RGB", f"{name} chromatic adaptation (colour-science), via CIE XYZ", _cat(name))
    for key, name in TRANSFORMS
)
BRADFORD, CAT02, CAT16 = METHODS
