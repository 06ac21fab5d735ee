"""The 27 bilinear reflection coefficients k^c_{d,e} (Granier & Damez 2004, sections 3, 5 and 6).

A :class:`Coefficients` holds the tensor ``K`` of shape (3, 3, 3) with ``K[e]`` the paper's matrix
K_e: ``K[e, c, d] = k^c_{e,d}`` (rows c, columns d). The product of two colours is
``(a ⊗ b)_c = sum_{e,d} a_e K[e, c, d] b_d`` (eq. 3).

Coefficients come from three places:

- :func:`compute_coefficients` derives them from colour matching functions for a working space
  (eqs. 4, 10-12), then projects them onto symmetry (eq. 5) and coherence (eq. 9);
- presets: ``iso_rgb_rr5227`` is the paper's section 5.3 table verbatim, ``classical`` the identity
  tensor (component-by-component product, the paper's footnote 2);
- :meth:`Coefficients.from_json`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

import numpy as np

#: Names accepted for the CIE observers, matched after :func:`canonical_key`.
CMFS = {
    "CIE 1931 2 Degree Standard Observer": ("1931", "cie1931", "cie19312", "2", "2deg"),
    "CIE 1964 10 Degree Standard Observer": ("1964", "cie1964", "cie196410", "10", "10deg"),
    "CIE 2015 2 Degree Standard Observer": ("2015", "cie2015", "cie20152"),
}
DEFAULT_CMFS = "CIE 1931 2 Degree Standard Observer"

#: Section 5.3 of RR-5227, printed as K_r, K_g, K_b with rows c and columns d, digits as printed.
ISO_RGB_RR5227 = (
    (
        (0.6533043776, 0.2708567778, 0.0758388444),
        (0.0594368555, -0.0413179278, -0.01811892773),
        (-0.01119056664, 0.0005536667, 0.0106368999),
    ),
    (
        (0.2708567778, -0.2135258222, -0.05733095555),
        (-0.0413179278, 0.9943860889, 0.0469318388),
        (0.0005536667, -0.04014829995, 0.0395946333),
    ),
    (
        (0.0758388444, -0.05733095555, -0.01850788891),
        (-0.01811892773, 0.0469318388, -0.02881291107),
        (0.0106368999, 0.0395946333, 0.9497684667),
    ),
)

CHANNELS = "rgb"


def canonical_key(name: str) -> str:
    """Lower-case a name and drop everything but letters and digits ("CIE 1931 2°" -> "cie19312")."""
    return re.sub(r"[^a-z0-9]", "", str(name).lower())


def classical_tensor() -> np.ndarray:
    """The identity tensor: k^c_{c,c} = 1 and 0 elsewhere, the component-wise product."""
    k = np.zeros((3, 3, 3))
    for i in range(3):
        k[i, i, i] = 1.0
    return k


def symmetry_residual(k: np.ndarray) -> float:
    """max |k^c_{d,e} - k^c_{e,d}| (eq. 5)."""
    return float(np.abs(k - k.transpose(2, 1, 0)).max())


def coherence_residual(k: np.ndarray) -> float:
    """max |K_r + K_g + K_b - I| (eq. 9)."""
    return float(np.abs(k.sum(axis=0) - np.eye(3)).max())


def project_symmetric_coherent(k: np.ndarray) -> np.ndarray:
    """The closest tensor (least squares over all 27 entries) that satisfies eqs. 5 and 9 exactly.

    For each output channel c, S = [k^c_{d,e}]_{d,e} must be symmetric with S·1 = u_c (the c-th unit
    vector). With r = u_c - S·1 and n = 3, the minimiser is
    S + (r 1ᵀ + 1 rᵀ)/n - (1ᵀr) 11ᵀ/n² (derivation in docs/coefficients.md).
    """
    k = np.asarray(k, dtype=np.float64)
    out = np.empty_like(k)
    ones = np.ones(3)
    for c in range(3):
        s = k[:, c, :]  # s[e, d] = k^c_{e,d}
        s = 0.5 * (s + s.T)
        r = np.eye(3)[c] - s @ ones
        out[:, c, :] = s + (np.outer(r, ones) + np.outer(ones, r)) / 3 - r.sum() / 9
    return out


@dataclass(frozen=True, eq=False)
class Coefficients:
    """The bilinear reflection coefficients, with where they came from.

    ``K[e, c, d] = k^c_{e,d}``: ``K[e]`` is the paper's K_e, rows c, columns d.
    """

    K: np.ndarray
    name: str
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        k = np.array(self.K, dtype=np.float64)
        if k.shape != (3, 3, 3) or not np.isfinite(k).all():
            raise ValueError(f"coefficients must be 27 finite numbers of shape (3, 3, 3), got {k.shape}")
        k.flags.writeable = False
        object.__setattr__(self, "K", k)

    # --- checks -------------------------------------------------------------------------------
    @property
    def symmetry_residual(self) -> float:
        return symmetry_residual(self.K)

    @property
    def coherence_residual(self) -> float:
        return coherence_residual(self.K)

    @property
    def determinants(self) -> tuple[float, float, float]:
        """det K_r, det K_g, det K_b: all non-zero lets pure primaries be divided by (section 4.1)."""
        return tuple(float(np.linalg.det(m)) for m in self.K)

    @property
    def diagonal(self) -> np.ndarray:
        """k^i_{i,i}: the energy of channel i that stays in channel i (section 6.1)."""
        return np.array([self.K[i, i, i] for i in range(3)])

    # --- control (section 6) -----------------------------------------------------------------
    def with_transfer(self, alpha) -> Coefficients:
        """Set the energy transferred to each channel: k'^i_{i,i} = 1 - α_i, k'^i_{j,k} = β_i k^i_{j,k}.

        β_i = α_i / (1 - k^i_{i,i}) keeps symmetry and coherence (section 6.2). α = 0 gives the
        classical product for that channel; α_i = 1 - k^i_{i,i} gives back these coefficients.
        """
        alpha = np.asarray(alpha, dtype=np.float64)
        if alpha.shape != (3,) or not np.isfinite(alpha).all():
            raise ValueError(f"alpha must be three finite numbers (r, g, b), got {alpha.tolist()}")
        k = self.K.copy()
        for i in range(3):
            free = 1.0 - self.K[i, i, i]
            if alpha[i] != 0 and abs(free) < 1e-12:
                raise ValueError(
                    f"channel {CHANNELS[i]} has no transfer to scale (k^{CHANNELS[i]}_{{{CHANNELS[i]},"
                    f"{CHANNELS[i]}}} = 1); start from coefficients with a transfer, not classical ones"
                )
            beta = alpha[i] / free if alpha[i] != 0 else 0.0
            k[:, i, :] *= beta
            k[i, i, i] = 1.0 - alpha[i]
        prov = {**self.provenance, "transfer_alpha": alpha.tolist(), "transfer_from": self.name}
        return Coefficients(k, f"{self.name} alpha=({', '.join(f'{a:g}' for a in alpha)})", prov)

    def blend(self, t: float) -> Coefficients:
        """One control from classical (t = 0) to these coefficients (t = 1).

        It is :meth:`with_transfer` with α_i = t (1 - k^i_{i,i}), which is exactly the linear
        interpolation (1 - t)·classical + t·K.
        """
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"blend must be a finite number, got {t}")
        out = self.with_transfer(t * (1.0 - self.diagonal))
        prov = {**self.provenance, "blend": t, "transfer_from": self.name}
        return Coefficients(out.K, f"{self.name} blend={t:g}", prov)

    # --- serialisation -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "convention": "K[e][c][d] = k^c_{e,d}; K[e] is the paper's K_e (rows c, columns d)",
            "K": self.K.tolist(),
            "provenance": self.provenance,
        }

    def to_json(self, **kwargs) -> str:
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_json(cls, text: str) -> Coefficients:
        data = json.loads(text)
        try:
            return cls(np.array(data["K"]), data["name"], data.get("provenance", {}))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a relight coefficients document: missing {exc}") from None

    def __str__(self) -> str:
        lines = [f"Coefficients {self.name}"]
        for key in ("space", "cmfs", "white", "source"):
            if key in self.provenance:
                lines.append(f"  {key}: {self.provenance[key]}")
        for e in range(3):
            lines.append(f"  K_{CHANNELS[e]} (rows c, columns d):")
            lines.extend("    " + "  ".join(f"{v: .10f}" for v in row) for row in self.K[e])
        dets = ", ".join(f"{d:.6g}" for d in self.determinants)
        lines.append(f"  symmetry residual (eq. 5):  {self.symmetry_residual:.3g}")
        lines.append(f"  coherence residual (eq. 9): {self.coherence_residual:.3g}")
        lines.append(f"  det K_r, K_g, K_b: {dets}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Coefficients({self.name!r})"


PRESETS = {
    "iso_rgb_rr5227": lambda: Coefficients(
        np.array(ISO_RGB_RR5227),
        "iso_rgb_rr5227",
        {
            "source": "Granier & Damez, Control on Color Reflection Behavior, INRIA RR-5227 (2004), "
            "section 5.3, ISO RGB, transcribed verbatim",
            "space": "ISO RGB (ISO 17321 unrendered RGB; Rec.709 primaries, D65)",
        },
    ),
    "classical": lambda: Coefficients(
        classical_tensor(), "classical", {"source": "identity tensor: component-wise product (footnote 2)"}
    ),
}


def resolve_cmfs(name: str) -> str:
    """The colour-science name of a CIE observer given any accepted spelling."""
    key = canonical_key(name)
    for full, aliases in CMFS.items():
        if key == canonical_key(full) or key in aliases:
            return full
    raise ValueError(f"unknown CMFs {name!r}; choose one of: 1931 (2°), 1964 (10°), 2015 (2°)")


def compute_coefficients(space, *, cmfs: str = DEFAULT_CMFS, white: str = "D65") -> Coefficients:
    """k^c_{d,e} = <b_d b_e, b̄_c>_W for a working space (eqs. 4, 10-12), then eqs. 5 and 9 enforced.

    ``space`` is a :class:`relight.colorimetry.spaces.WorkingSpace`. The RGB colour matching functions are
    b̄ = M⁻¹ x̄ȳz̄ with M the space's RGB->XYZ matrix. Inner products are weighted by the white's SPD W
    (``<f, g>_W = Σ f g W Δλ``): a reflectance's RGB is then its colour under that white, and a light's
    RGB is relative to it, which is how a working space with white point W reads its pixels. Each b̄_c is
    normalised so that <b̄_c, 1>_W = 1, i.e. the white is (1, 1, 1) (section 5.1). ``white="E"`` gives
    the paper's unweighted inner product; the normalisation then rescales the channels to E = (1,1,1).
    """
    import colour  # heavy (about 1.5 s): only where coefficients are computed

    cmfs_name = resolve_cmfs(cmfs)
    observer = colour.MSDS_CMFS[cmfs_name]
    wavelengths = observer.wavelengths
    if canonical_key(white) == "e":
        weight = np.ones_like(wavelengths)
        white_name = "E"
    else:
        illuminants = {canonical_key(k): k for k in colour.SDS_ILLUMINANTS}
        if canonical_key(white) not in illuminants:
            raise ValueError(f"unknown white {white!r}; use a CIE illuminant name such as D65, D60 or E")
        white_name = illuminants[canonical_key(white)]
        sd = colour.SDS_ILLUMINANTS[white_name]
        weight = np.interp(wavelengths, sd.wavelengths, sd.values)  # linear; held constant outside
    weight = weight / weight.max()

    bbar = np.linalg.inv(space.rgb_to_xyz) @ observer.values.T  # (3, n): RGB CMFs
    white_rgb = bbar @ weight
    bbar = bbar / white_rgb[:, None]  # the white is (1, 1, 1)
    gram = (bbar * weight) @ bbar.T  # eq. 12: M⁻¹ = [<b̄_i, b̄_j>]
    basis = np.linalg.solve(gram, bbar)  # eq. 11: b = M b̄, dual to b̄
    raw = np.einsum("el,cl,dl,l->ecd", basis, bbar, basis, weight)  # K[e, c, d] = <b_e b_d, b̄_c>
    k = project_symmetric_coherent(raw)
    provenance = {
        "source": "computed from colour matching functions (eqs. 4, 10-12), projected onto eqs. 5 and 9",
        "space": space.name,
        "config": space.config_name,
        "cmfs": cmfs_name,
        "white": white_name,
        "wavelengths_nm": [float(wavelengths[0]), float(wavelengths[-1]), float(wavelengths[1] - wavelengths[0])],
        "white_rgb_before_normalisation": white_rgb.tolist(),
        "coherence_residual_before_projection": coherence_residual(raw),
        "max_projection_change": float(np.abs(k - raw).max()),
        "rgb_to_xyz": space.rgb_to_xyz.tolist(),
    }
    return Coefficients(k, f"{space.name} ({cmfs_name}, white {white_name})", provenance)


def is_preset(name) -> bool:
    """Whether ``name`` is one of :data:`PRESETS` (matched ignoring case and punctuation)."""
    return isinstance(name, str) and canonical_key(name) in {canonical_key(p) for p in PRESETS}
