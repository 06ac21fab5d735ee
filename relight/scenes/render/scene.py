"""Scenes as plain data: parallelogram quads with a material name, an emission factor and flags.

Two built-in scenes: the measured Cornell box (paper fig. 4) and a colourful "lounge" in the spirit of
fig. 5, whose lamps face a blue ceiling so that most of the light reaching the room is indirect and blue.
Material names are keys of :func:`relight.scenes.render.spectra.reflectance`.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

#: Emitted radiance of the lights, relative to a D65 of luminance 1: chosen so that lit white surfaces
#: are near 1 in the EXR (the ΔE00 comparisons are normalised and do not depend on it).
LIGHT_RADIANCE = {"cornell": 40.0, "lounge": 8.0}


@dataclass(frozen=True)
class Quad:
    """A planar parallelogram ``p0, p1, p2, p3`` (p2 = p1 + p3 - p0), front face counter-clockwise.

    ``emission`` scales the scene's light SPD (radiosity of the emitter); ``occluder`` marks quads that
    can cast shadows (the walls of a convex room never do); ``visible`` is False for the Cornell box's
    open front, a black sink that closes the enclosure for radiosity but is not drawn. ``surface`` names
    the object the quad belongs to ("floor", "tall block"), for errors reported per surface.
    """

    corners: np.ndarray
    material: str
    emission: float = 0.0
    occluder: bool = False
    visible: bool = True
    surface: str = ""

    @property
    def normal(self) -> np.ndarray:
        p0, p1, _, p3 = self.corners
        n = np.cross(p1 - p0, p3 - p0)
        return n / np.linalg.norm(n)

    @property
    def area(self) -> float:
        p0, p1, _, p3 = self.corners
        return float(np.linalg.norm(np.cross(p1 - p0, p3 - p0)))

    def split(self, nu: int, nv: int) -> list[Quad]:
        """``nu`` x ``nv`` equal sub-quads with the same material and flags."""
        p0, p1, _, p3 = self.corners
        u, v = (p1 - p0) / nu, (p3 - p0) / nv
        out = []
        for i in range(nu):
            for j in range(nv):
                a = p0 + i * u + j * v
                out.append(
                    Quad(
                        np.array([a, a + u, a + u + v, a + v]),
                        self.material,
                        self.emission,
                        self.occluder,
                        self.visible,
                        self.surface,
                    )
                )
        return out


@dataclass(frozen=True)
class Camera:
    eye: tuple
    target: tuple
    up: tuple
    fov_deg: float


@dataclass(frozen=True)
class Scene:
    name: str
    quads: tuple[Quad, ...]
    camera: Camera
    unit: float  # metres per scene unit, for near planes and epsilons
    default_light: str = "white"
    notes: dict = field(default_factory=dict)

    @property
    def materials(self) -> list[str]:
        return sorted({q.material for q in self.quads})

    @property
    def surfaces(self) -> list[str]:
        """Surface names in the order they first appear."""
        return list(dict.fromkeys(q.surface for q in self.quads))


def _quad(corners, material, toward, **kw) -> Quad:
    """A quad whose corner order is flipped if needed so that its normal points at ``toward``."""
    c = np.asarray(corners, dtype=np.float64)
    q = Quad(c, material, **kw)
    if np.dot(q.normal, np.asarray(toward) - c.mean(axis=0)) < 0:
        q = Quad(c[::-1].copy(), material, **kw)
    return q


def _parallelogram(p0, p1, p3):
    p0, p1, p3 = (np.asarray(p, dtype=np.float64) for p in (p0, p1, p3))
    return np.array([p0, p1, p1 + p3 - p0, p3])


def _box(bottom, top, material, surface):
    """The top and four sides of a block given by its bottom and top corner rings, facing outwards."""
    bottom, top = np.asarray(bottom, float), np.asarray(top, float)
    centre = np.vstack([bottom, top]).mean(axis=0)
    away = lambda c: 2 * c.mean(axis=0) - centre  # noqa: E731 - a point outside, beyond the face
    faces = [top] + [np.array([bottom[i], bottom[(i + 1) % 4], top[(i + 1) % 4], top[i]]) for i in range(4)]
    return [_quad(f, material, away(f), occluder=True, surface=surface) for f in faces]


@functools.lru_cache(maxsize=1)
def cornell_data() -> dict:
    """The measured Cornell box (relight/data/cornell_box_spectra.json; provenance in its README)."""
    return json.loads(resources.files("relight").joinpath("data/cornell_box_spectra.json").read_text())


def cornell() -> Scene:
    """The Cornell box in mm: floor, ceiling and back wall white, red and green side walls, two white blocks.

    The luminaire is lowered by 0.5 mm off the ceiling (as Mitsuba does) and faces down; the open
    front (z = 0) is an invisible black quad so that radiosity sees a closed enclosure.
    """
    g = cornell_data()["geometry_mm"]
    inside = np.array([278.0, 274.4, 279.6])
    quads = [
        _quad(g["floor"], "white", inside, surface="floor"),
        _quad(g["ceiling"], "white", inside, surface="ceiling"),
        _quad(g["back_wall"], "white", inside, surface="back wall"),
        _quad(g["red_wall"], "red", inside, surface="red wall"),
        _quad(g["green_wall"], "green", inside, surface="green wall"),
    ]
    light = np.array(g["light"], float) - [0, 0.5, 0]
    down = light.mean(axis=0) - [0, 1, 0]
    quads.append(_quad(light, "light_surface", down, emission=LIGHT_RADIANCE["cornell"], surface="light"))
    for block in ("short_block", "tall_block"):
        quads += _box(g[block]["bottom"], g[block]["top"], "white", block.replace("_", " "))
    front = [[556.0, 0, 0], [0, 0, 0], [0, 548.8, 0], [556.0, 548.8, 0]]
    quads.append(_quad(front, "black", inside, visible=False, surface="open front"))
    cam = cornell_data()["camera"]
    eye = np.array(cam["position"], float)
    camera = Camera(tuple(eye), tuple(eye + cam["look_direction"]), tuple(cam["up"]), cam["fov_deg"])
    return Scene("cornell", tuple(quads), camera, unit=1e-3, notes={"source": "relight/data/cornell_box_spectra.json"})


def lounge() -> Scene:
    """A 6 x 3 x 5 m room in metres (paper fig. 5): a blue ceiling lit by two upward-facing lamps.

    Walls: moderate red (left), yellow (right), white (back, with a red and a cyan painting), green
    (front, behind the camera); grey floor; a magenta sofa block. ColorChecker N Ohta reflectances.
    """
    W, H, D = 6.0, 3.0, 5.0
    inside = np.array([W / 2, H / 2, D / 2])
    P = _parallelogram
    quads = [
        _quad(P([0, 0, 0], [W, 0, 0], [0, 0, D]), "cc:neutral 6.5 (.44 D)", inside, surface="floor"),
        _quad(P([0, H, 0], [W, H, 0], [0, H, D]), "cc:blue", inside, surface="ceiling"),
        _quad(P([0, 0, 0], [0, H, 0], [0, 0, D]), "cc:moderate red", inside, surface="left wall"),
        _quad(P([W, 0, 0], [W, H, 0], [W, 0, D]), "cc:yellow", inside, surface="right wall"),
        _quad(P([0, 0, D], [W, 0, D], [0, H, D]), "cc:white 9.5 (.05 D)", inside, surface="back wall"),
        _quad(P([0, 0, 0], [W, 0, 0], [0, H, 0]), "cc:green", inside, surface="front wall"),
        # paintings 1 cm in front of the back wall; the left one red as in fig. 5
        _quad(
            P([0.8, 1.0, D - 0.01], [2.3, 1.0, D - 0.01], [0.8, 2.2, D - 0.01]),
            "cc:red",
            inside,
            surface="red painting",
        ),
        _quad(
            P([3.7, 1.0, D - 0.01], [5.2, 1.0, D - 0.01], [3.7, 2.2, D - 0.01]),
            "cc:cyan",
            inside,
            surface="cyan painting",
        ),
    ]
    # two lamps: emitting squares at 1.8 m facing the ceiling, on thin dark shades that hide them from below
    for x, z in ((1.2, 2.0), (4.8, 2.0)):
        top = P([x - 0.25, 1.8, z - 0.25], [x + 0.25, 1.8, z - 0.25], [x - 0.25, 1.8, z + 0.25])
        lamp = dict(emission=LIGHT_RADIANCE["lounge"], surface="lamps")
        quads.append(_quad(top, "cc:white 9.5 (.05 D)", top.mean(axis=0) + UP, **lamp))
        shade = top - 0.005 * UP
        quads.append(_quad(shade, "cc:black 2 (1.5 D)", shade.mean(axis=0) - UP, occluder=True, surface="shades"))
    bottom = np.array([[1.5, 0, 3.6], [4.5, 0, 3.6], [4.5, 0, 4.4], [1.5, 0, 4.4]])
    quads += _box(bottom, bottom + 0.8 * UP, "cc:magenta", "sofa")
    camera = Camera((3.0, 1.5, 0.2), (3.0, 1.5, 5.0), (0, 1, 0), 70.0)
    return Scene("lounge", tuple(quads), camera, unit=1.0)


UP = np.array([0.0, 1.0, 0.0])

SCENES = {"cornell": cornell, "lounge": lounge}


def scene(name: str) -> Scene:
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; choose one of: {', '.join(SCENES)}")
    return SCENES[name]()
