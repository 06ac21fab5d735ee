"""The coefficients of a working space by name: a preset, the checked-in table, or computed from CMFs.

:func:`relight.maths.coefficients.compute_coefficients` holds the maths; this module names the space
(through OCIO) and keeps the table of the built-in studio config's spaces that ships with relight.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from relight.colorimetry.spaces import BUILTIN_CONFIG, URI_SCHEME, load_config, spaces, working_space
from relight.maths.coefficients import (
    CMFS,
    DEFAULT_CMFS,
    PRESETS,
    Coefficients,
    canonical_key,
    compute_coefficients,
    is_preset,
    resolve_cmfs,
)


def coefficients(space: str = "lin_rec709", *, cmfs: str = DEFAULT_CMFS, white: str = "D65", config=None):
    """Coefficients for a preset name or a working space of an OCIO config.

    Examples
    --------
    >>> K = coefficients("iso_rgb_rr5227")
    >>> K.K.shape
    (3, 3, 3)
    >>> round(K.coherence_residual, 9)
    0.0
    """
    if is_preset(space):
        return next(f() for p, f in PRESETS.items() if canonical_key(p) == canonical_key(space))
    return for_space(working_space(space, config=config), cmfs=cmfs, white=white)


# --- the checked-in table ---------------------------------------------------------------------------
# Computing coefficients needs colour-science, whose import (0.5-1.5 s) dwarfs a one-file relight; the
# studio config's spaces are therefore computed once by scripts/make_coefficient_table.py and stored.

TABLE = Path(__file__).resolve().parents[1] / "data" / "coefficients.json"


@functools.lru_cache(maxsize=1)
def _table() -> dict:
    if not TABLE.exists():
        return {}
    entries = json.loads(TABLE.read_text())["entries"]
    return {(e["provenance"]["space"], e["provenance"]["cmfs"], e["provenance"]["white"]): e for e in entries}


def for_space(space, *, cmfs: str = DEFAULT_CMFS, white: str = "D65") -> Coefficients:
    """:func:`compute_coefficients`, answered from the checked-in table when it holds this space with
    the same RGB->XYZ matrix (to 1e-12), observer and white; computed otherwise."""
    cmfs_name = resolve_cmfs(cmfs)
    entry = _table().get((space.name, cmfs_name, "D65" if canonical_key(white) == "d65" else None))
    if entry is not None and np.allclose(entry["provenance"]["rgb_to_xyz"], space.rgb_to_xyz, rtol=0, atol=1e-12):
        provenance = {**entry["provenance"], "config": space.config_name, "table": "relight/data/coefficients.json"}
        return Coefficients(np.array(entry["K"]), entry["name"], provenance)
    return compute_coefficients(space, cmfs=cmfs, white=white)


def write_table(path: Path = TABLE) -> None:
    """Compute every scene-linear space of the built-in studio config, for each CIE observer, white D65."""
    config = load_config(URI_SCHEME + BUILTIN_CONFIG)  # never $OCIO: the table ships for the built-in config
    entries = [
        compute_coefficients(working_space(name, config=config), cmfs=observer, white="D65").to_dict()
        for name in spaces(config)
        for observer in CMFS
    ]
    text = json.dumps({"generated_by": "python scripts/make_coefficient_table.py", "entries": entries}, indent=1)
    Path(path).write_text(text + "\n")
