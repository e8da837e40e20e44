"""Object classes of SimScenes: nuScenes-like sizes, colours, and the boxes ("parts") drawn for each.

An object is labelled by ONE oriented 3-D box (centre on the ground, length along its heading,
size l x w x h), as nuScenes annotates it; for the camera it is drawn as a few sub-boxes
(body, cabin, wheels, ...) inside that box so that a car looks like a car and a barrier does not.
Sizes: mean and spread close to the nuScenes train-set statistics (metres, l, w, h).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObjectClass:
    name: str
    category: str | None  # nuScenes category name; None: not annotated in nuScenes (background)
    vehicle: bool  # part of the nuScenes `vehicle.*` meta-class (the segmentation target)
    mean: tuple[float, float, float]  # l, w, h (m)
    std: tuple[float, float, float]
    colours: tuple[tuple[int, int, int], ...]  # RGB palette the body colour is drawn from


_CAR_COLOURS = ((200, 200, 205), (30, 30, 35), (150, 20, 25), (25, 50, 120), (120, 125, 130),
                (235, 235, 230), (60, 90, 60), (180, 150, 60), (90, 60, 40), (40, 110, 160))

CLASSES: dict[str, ObjectClass] = {c.name: c for c in (
    ObjectClass("car", "vehicle.car", True, (4.63, 1.97, 1.74), (0.45, 0.18, 0.20), _CAR_COLOURS),
    ObjectClass("truck", "vehicle.truck", True, (6.9, 2.5, 2.8), (1.6, 0.3, 0.5),
                ((220, 220, 215), (180, 40, 30), (40, 70, 140), (90, 90, 95), (230, 200, 60))),
    ObjectClass("bus", "vehicle.bus.rigid", True, (11.0, 2.9, 3.4), (1.3, 0.1, 0.2),
                ((230, 180, 30), (200, 40, 40), (40, 90, 170), (235, 235, 235))),
    ObjectClass("trailer", "vehicle.trailer", True, (10.0, 2.8, 3.6), (2.5, 0.2, 0.4),
                ((210, 210, 210), (150, 150, 160), (120, 40, 30))),
    ObjectClass("construction_vehicle", "vehicle.construction", True, (6.4, 2.8, 3.2), (1.2, 0.3, 0.5),
                ((235, 180, 20), (220, 120, 20))),
    ObjectClass("motorcycle", "vehicle.motorcycle", True, (2.1, 0.8, 1.5), (0.2, 0.1, 0.15),
                ((30, 30, 30), (180, 30, 30), (40, 40, 120), (200, 200, 200))),
    ObjectClass("bicycle", "vehicle.bicycle", True, (1.7, 0.6, 1.3), (0.15, 0.08, 0.15),
                ((40, 40, 40), (30, 120, 60), (170, 40, 40), (220, 220, 220))),
    ObjectClass("pedestrian", "human.pedestrian.adult", False, (0.73, 0.67, 1.75), (0.15, 0.12, 0.15),
                ((40, 40, 50), (150, 40, 40), (40, 60, 120), (200, 190, 160), (90, 110, 60))),
    ObjectClass("barrier", "movable_object.barrier", False, (0.5, 2.5, 0.98), (0.1, 0.4, 0.1),
                ((230, 230, 225), (200, 50, 40), (160, 160, 155))),
    ObjectClass("traffic_cone", "movable_object.trafficcone", False, (0.41, 0.41, 1.0), (0.05, 0.05, 0.15),
                ((240, 110, 20),)),
    ObjectClass("pole", None, False, (0.3, 0.3, 5.0), (0.05, 0.05, 1.5),
                ((110, 110, 110), (70, 75, 70))),
    ObjectClass("building", None, False, (16.0, 10.0, 9.0), (6.0, 3.0, 5.0),
                ((170, 160, 150), (150, 80, 60), (200, 190, 170), (120, 120, 125), (210, 200, 160))),
    ObjectClass("tree", None, False, (3.5, 3.5, 6.0), (1.0, 1.0, 1.5),
                ((40, 100, 40), (60, 120, 45), (30, 80, 35))),
)}

VEHICLE_CLASSES = tuple(n for n, c in CLASSES.items() if c.vehicle)
# Share of each vehicle class among sampled vehicles (roughly the nuScenes mix).
VEHICLE_MIX = {"car": 0.64, "truck": 0.11, "bus": 0.04, "trailer": 0.03, "construction_vehicle": 0.03,
               "motorcycle": 0.07, "bicycle": 0.08}


def sample_size(name: str, rng: np.random.Generator) -> tuple[float, float, float]:
    c = CLASSES[name]
    size = rng.normal(c.mean, c.std)
    size = np.maximum(size, 0.5 * np.asarray(c.mean))  # no degenerate boxes from the tails
    return tuple(float(v) for v in size)


def sample_colour(name: str, rng: np.random.Generator) -> tuple[float, float, float]:
    palette = CLASSES[name].colours
    base = np.asarray(palette[rng.integers(len(palette))], dtype=np.float64)
    return tuple(float(v) for v in np.clip(base * rng.uniform(0.85, 1.15) + rng.normal(0, 8, 3), 0, 255))


_GLASS = (45, 55, 70)
_TYRE = (20, 20, 22)
_SKIN = (200, 160, 130)
_TRUNK = (90, 65, 40)


def object_parts(name: str, size, colour) -> list[tuple[tuple, tuple, tuple]]:
    """Sub-boxes of an object in its own frame, drawn bottom to top.

    Returns [(centre_bottom (x, y, z), size (l, w, h), colour RGB)], where x is along the heading,
    z is the height of the sub-box's bottom face. Every sub-box stays inside the object's box.
    """
    l, w, h = size
    c = tuple(colour)
    if name == "car":
        wheels = [((s * 0.32 * l, 0.0, 0.0), (0.2 * l, w, 0.32 * h), _TYRE) for s in (1, -1)]
        return wheels + [((0.0, 0.0, 0.22 * h), (l, w, 0.36 * h), c),
                         ((-0.08 * l, 0.0, 0.58 * h), (0.5 * l, 0.88 * w, 0.42 * h), _GLASS)]
    if name in ("truck", "construction_vehicle"):
        wheels = [((s * 0.33 * l, 0.0, 0.0), (0.16 * l, w, 0.25 * h), _TYRE) for s in (1, -1)]
        cab_colour = c if name == "truck" else (60, 60, 60)
        return wheels + [((0.39 * l, 0.0, 0.2 * h), (0.22 * l, w, 0.6 * h), cab_colour),
                         ((0.39 * l, 0.0, 0.8 * h), (0.22 * l, 0.92 * w, 0.2 * h), _GLASS),
                         ((-0.11 * l, 0.0, 0.2 * h), (0.78 * l, w, 0.8 * h), c)]
    if name == "bus":
        wheels = [((s * 0.35 * l, 0.0, 0.0), (0.1 * l, w, 0.18 * h), _TYRE) for s in (1, -1)]
        return wheels + [((0.0, 0.0, 0.12 * h), (l, w, 0.5 * h), c),
                         ((0.0, 0.0, 0.62 * h), (l, w, 0.26 * h), _GLASS),
                         ((0.0, 0.0, 0.88 * h), (l, w, 0.12 * h), c)]
    if name == "trailer":
        return [((-0.3 * l, 0.0, 0.0), (0.2 * l, w, 0.25 * h), _TYRE),
                ((0.0, 0.0, 0.25 * h), (l, w, 0.75 * h), c)]
    if name in ("motorcycle", "bicycle"):
        return [((0.0, 0.0, 0.0), (l, 0.3 * w, 0.55 * h), c),
                ((-0.1 * l, 0.0, 0.55 * h), (0.3 * l, 0.7 * w, 0.45 * h), (60, 60, 70))]
    if name == "pedestrian":
        return [((0.0, 0.0, 0.0), (0.5 * l, 0.6 * w, 0.5 * h), (50, 50, 60)),
                ((0.0, 0.0, 0.5 * h), (0.6 * l, w, 0.36 * h), c),
                ((0.0, 0.0, 0.86 * h), (0.35 * l, 0.35 * w, 0.14 * h), _SKIN)]
    if name == "traffic_cone":
        return [((0.0, 0.0, 0.0), (l, w, 0.1 * h), c), ((0.0, 0.0, 0.1 * h), (0.5 * l, 0.5 * w, 0.9 * h), c)]
    if name == "tree":
        return [((0.0, 0.0, 0.0), (0.12 * l, 0.12 * w, 0.4 * h), _TRUNK),
                ((0.0, 0.0, 0.4 * h), (l, w, 0.6 * h), c)]
    return [((0.0, 0.0, 0.0), (l, w, h), c)]  # barrier, pole, building: one block
