"""The scene description the renderer draws and the labels are computed from.

A `Scene` lives in one metric frame (x forward, y left, z up; the ego frame when rendered):
flat ground z = 0 covered by convex ground quads (drawn in list order: ground, plots, sidewalks,
roads, markings), the drivable polygons (the road quads), and objects as oriented boxes.
Tests build scenes by hand; `layout.generate_world` builds random ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from lara.data.bev import box_footprint
from lara.data.simscenes.objects import CLASSES, object_parts


@dataclass(frozen=True)
class SceneObject:
    """One object: class name, footprint centre (x, y) on the ground, heading yaw (rad), size l x w x h."""

    cls: str
    center: tuple[float, float]
    yaw: float
    size: tuple[float, float, float]
    colour: tuple[float, float, float] = (128.0, 128.0, 128.0)

    def __post_init__(self):
        if self.cls not in CLASSES:
            raise ValueError(f"unknown object class {self.cls!r}; known: {sorted(CLASSES)}")

    @property
    def vehicle(self) -> bool:
        return CLASSES[self.cls].vehicle

    def footprint(self) -> np.ndarray:
        """[4, 2] bottom corners (m)."""
        return box_footprint(self.center, self.size[0], self.size[1], self.yaw)


@dataclass(frozen=True)
class Lighting:
    name: str = "day"
    sky_top: tuple = (95, 140, 200)  # RGB at the top of the image
    sky_horizon: tuple = (190, 210, 230)
    sun: tuple = (0.4, 0.3, 0.85)  # direction towards the light (ego frame), normalised when used
    ambient: float = 0.55
    diffuse: float = 0.5
    exposure: float = 1.0  # global gain
    haze_distance: float = 120.0  # m: colours fade to the horizon colour with distance
    noise: float = 3.0  # sensor noise std (8-bit levels)


LIGHTINGS = {
    "day": Lighting(),
    "dusk": Lighting("dusk", (60, 60, 110), (230, 140, 90), (-0.6, 0.5, 0.25), 0.45, 0.45, 0.8, 90.0, 4.0),
    "night": Lighting("night", (5, 8, 20), (30, 35, 55), (0.2, 0.2, 0.9), 0.28, 0.12, 0.75, 45.0, 6.0),
}


@dataclass
class Scene:
    """Ground quads, drivable polygons, objects and lighting in one frame."""

    ground: list = field(default_factory=list)  # [(quad [4, 2], RGB)], drawn in order
    drivable: list = field(default_factory=list)  # [polygon [K, 2]] (their union is drivable)
    objects: list = field(default_factory=list)  # [SceneObject]
    lighting: Lighting = field(default_factory=Lighting)
    base_colour: tuple = (95, 110, 70)  # ground outside every quad
    base_extent: float = 400.0  # m: half size of the base ground square
    description: dict = field(default_factory=dict)  # layout parameters (for splits/debugging)

    def transformed(self, x: float, y: float, yaw: float) -> "Scene":
        """The scene expressed in the frame of a pose (x, y, yaw) given in this scene's frame."""
        c, s = math.cos(yaw), math.sin(yaw)
        rot_t = np.array([[c, s], [-s, c]])  # inverse rotation

        def move(pts):
            return (np.asarray(pts, dtype=np.float64) - [x, y]) @ rot_t.T

        objects = [replace(o, center=tuple(move(o.center)), yaw=o.yaw - yaw) for o in self.objects]
        lighting = self.lighting
        sun = np.asarray(lighting.sun, dtype=np.float64)
        sun_xy = rot_t @ sun[:2]
        lighting = replace(lighting, sun=(float(sun_xy[0]), float(sun_xy[1]), float(sun[2])))
        return Scene(
            ground=[(move(q), col) for q, col in self.ground],
            drivable=[move(p) for p in self.drivable],
            objects=objects,
            lighting=lighting,
            base_colour=self.base_colour,
            base_extent=self.base_extent,
            description=dict(self.description),
        )


# Box faces as corner indices; corners ordered (x-, x+) x (y-, y+) x (z-, z+) with bit pattern zyx.
_FACES = np.array(
    [[1, 3, 7, 5], [0, 4, 6, 2], [2, 6, 7, 3], [0, 1, 5, 4], [4, 5, 7, 6], [0, 2, 3, 1]]
)  # +x, -x, +y, -y, +z, -z
_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
_CORNER_SIGNS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)


@dataclass
class CompiledScene:
    """The scene as flat arrays: what the renderer projects for every camera."""

    ground_quads: np.ndarray  # [G, 4, 3] (z = 0), drawn first, in order
    ground_colours: np.ndarray  # [G, 3] float
    face_quads: np.ndarray  # [F, 4, 3] object faces
    face_normals: np.ndarray  # [F, 3]
    face_colours: np.ndarray  # [F, 3] float, unshaded
    face_object: np.ndarray  # [F] int: index into scene.objects
    face_order: np.ndarray  # [F] int: draw order inside an object (parts bottom to top)
    footprints: np.ndarray  # [N, 4, 2] object footprints (for depth ordering)
    vehicle: np.ndarray  # [N] bool


def compile_scene(scene: Scene) -> CompiledScene:
    e = scene.base_extent
    base = np.array([[-e, -e], [e, -e], [e, e], [-e, e]], dtype=np.float64)
    quads2 = [base] + [np.asarray(q, dtype=np.float64) for q, _ in scene.ground]
    colours = [scene.base_colour] + [col for _, col in scene.ground]
    ground = np.zeros((len(quads2), 4, 3))
    ground[:, :, :2] = np.stack(quads2)

    centres, sizes, part_colours, yaws, owners, orders, lifted = [], [], [], [], [], [], []
    for k, obj in enumerate(scene.objects):
        c, s = math.cos(obj.yaw), math.sin(obj.yaw)
        for p, (offset, size, colour) in enumerate(object_parts(obj.cls, obj.size, obj.colour)):
            ox, oy, oz = offset
            centres.append((obj.center[0] + c * ox - s * oy, obj.center[1] + s * ox + c * oy, oz))
            sizes.append(size)
            part_colours.append(colour)
            yaws.append(obj.yaw)
            owners.append(k)
            orders.append(p)
            lifted.append(oz > 1e-6)
    n_parts = len(centres)
    if n_parts:
        centres = np.asarray(centres)
        sizes = np.asarray(sizes)
        yaws = np.asarray(yaws)
        cs, sn = np.cos(yaws), np.sin(yaws)
        rot = np.zeros((n_parts, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = cs, -sn, sn, cs, 1.0
        local = (_CORNER_SIGNS[None] - [0.5, 0.5, 0.0]) * sizes[:, None, :]  # [P, 8, 3], z from 0 to h
        corners = np.einsum("pij,pkj->pki", rot, local) + centres[:, None, :]
        quads = corners[:, _FACES]  # [P, 6, 4, 3]
        normals = np.einsum("pij,fj->pfi", rot, _NORMALS)  # [P, 6, 3]
        # A bottom face is only ever seen when the part floats (a tree crown).
        keep = np.ones((n_parts, 6), dtype=bool)
        keep[:, 5] = np.asarray(lifted)
        face_quads = quads[keep]
        face_normals = normals[keep]
        rep = lambda a: np.repeat(np.asarray(a)[:, None], 6, axis=1)[keep]  # noqa: E731
        face_colours = np.repeat(np.asarray(part_colours, dtype=np.float64)[:, None, :], 6, axis=1)[keep]
        face_object = rep(owners)
        face_order = rep(orders)
    else:
        face_quads = np.zeros((0, 4, 3))
        face_normals = np.zeros((0, 3))
        face_colours = np.zeros((0, 3))
        face_object = np.zeros(0, dtype=int)
        face_order = np.zeros(0, dtype=int)
    footprints = (np.stack([o.footprint() for o in scene.objects]) if scene.objects else np.zeros((0, 4, 2)))
    return CompiledScene(
        ground_quads=ground,
        ground_colours=np.asarray(colours, dtype=np.float64),
        face_quads=face_quads,
        face_normals=face_normals,
        face_colours=face_colours,
        face_object=face_object.astype(np.int64),
        face_order=face_order.astype(np.int64),
        footprints=footprints,
        vehicle=np.array([o.vehicle for o in scene.objects], dtype=bool),
    )
