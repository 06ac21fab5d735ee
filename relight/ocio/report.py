"""The import side: what relight makes of a config (``relight ocio spaces``).

:func:`spaces_report` lists the config's roles, its routes to CIE XYZ, and every working space (active
and inactive, marked) with the matrix OCIO's processor gives it, or why it has none. A config with no
working space at all, or none with a matrix, is refused after the listing (:class:`NoWorkingSpace`).
"""

from __future__ import annotations

from ..errors import RelightError, UsageError

ROLES = ("scene_linear", "aces_interchange", "cie_xyz_d65_interchange", "reference")


class NoWorkingSpace(UsageError):
    """The config has no usable working space; ``report`` is what was found."""

    def __init__(self, message, report: dict):
        super().__init__(message)
        self.report = report


def spaces_report(config=None, *, primaries=None) -> dict:
    """The config's roles, XYZ routes and each working space's matrices, read from the config.

    Raises :class:`NoWorkingSpace` (a :class:`~relight.errors.UsageError`, with the report) when the
    config has no scene-linear space, or none that reaches CIE XYZ.
    """
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import config_name, load_config, route_for, spaces, xyz_routes

    cfg = load_config(config)
    if primaries is not None:
        from relight.colorimetry.stated_primaries import with_stated_primaries

        cfg = with_stated_primaries(cfg, primaries)
    roles = {r: cfg.getRoleColorSpace(r) for r in ROLES}
    result = {
        "config": config_name(cfg),
        "profile": f"{cfg.getMajorVersion()}.{cfg.getMinorVersion()}",
        "roles": {k: v for k, v in roles.items() if v},
        "xyz_routes": [r.how for r in xyz_routes(cfg)],
        "spaces": [],
    }
    active = set(spaces(cfg))
    for name in spaces(cfg, include_inactive=True):
        cs = cfg.getColorSpace(name)
        entry = {"name": name, "aliases": list(cs.getAliases()), "inactive": name not in active}
        try:
            route, m = route_for(cfg, name)
        except RelightError as exc:
            entry["error"] = str(exc)
        except (ValueError, ocio.Exception, ocio.ExceptionMissingFile) as exc:
            entry["error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        else:
            entry.update(rgb_to_xyz_d65=m.tolist(), route=route.how)
        result["spaces"].append(entry)
    from .missing import missing_lines

    result["missing_files"] = missing_lines(cfg)  # each missing LUT and what it breaks; the rest is listed
    display = [cs.getName() for cs in cfg.getColorSpaces(ocio.SEARCH_REFERENCE_SPACE_DISPLAY, ocio.COLORSPACE_ALL)]
    if not result["spaces"]:
        what = f"only display-referred colour spaces ({len(display)})" if display else "no scene-linear colour space"
        raise NoWorkingSpace(
            f"{result['config']} has no working space: {what}; relight works in a scene-linear one", result
        )
    if all("error" in s for s in result["spaces"]):
        first = result["spaces"][0]["error"]
        raise NoWorkingSpace(f"no working space of {result['config']} has a matrix to CIE XYZ: {first}", result)
    return result
