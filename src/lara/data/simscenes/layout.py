"""Random street worlds: road layout, sidewalks, plots, vehicles and distractors.

Everything is built in a "road frame" (the main road runs along +x near the origin), then
expressed in the frame of the ego car, which drives in a right-hand lane of the main road.
Traffic drives on the right. Drivable area = the road quads (lanes and parking strips).
Objects never interpenetrate: each new footprint is tested (separating axes) against every
footprint placed before, and objects off the road are also tested against the road quads.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import partial

import numpy as np

from lara.data.bev import box_footprint, points_in_polygon
from lara.data.simscenes.objects import VEHICLE_MIX, sample_colour, sample_size
from lara.data.simscenes.scene import LIGHTINGS, Lighting, Scene, SceneObject

LAYOUTS = ("straight", "crossing", "t_junction", "curve")
EGO_SIZE = (4.8, 2.0)  # footprint kept free around the ego (its rear axle is the origin)


@dataclass(frozen=True)
class SceneOptions:
    """What a random world contains; every field is a (min, max) count or a parameter."""

    layouts: tuple = LAYOUTS
    lanes_per_direction: tuple = (1, 3)
    lane_width: float = 3.3
    vehicles: tuple = (10, 30)  # vehicles in the world (on lanes, parking strips, parking lots)
    parked_share: float = 0.35  # share of vehicles parked at the kerb or in parking lots
    pedestrians: tuple = (2, 14)
    barriers: tuple = (0, 6)
    cones: tuple = (0, 8)
    poles: tuple = (4, 12)
    trees: tuple = (4, 16)
    buildings: tuple = (6, 16)
    placement_range: float = 60.0  # m: object centres lie within this distance of the ego
    lightings: tuple = (("day", 0.6), ("dusk", 0.25), ("night", 0.15))

    def __post_init__(self):
        unknown = [lay for lay in self.layouts if lay not in LAYOUTS]
        if not self.layouts or unknown:
            raise ValueError(f"scene layouts must be a non-empty subset of {LAYOUTS}, got {self.layouts}")
        for name in ("lanes_per_direction", "vehicles", "pedestrians", "barriers", "cones", "poles", "trees",
                     "buildings"):
            lo, hi = getattr(self, name)
            if lo < 0 or hi < lo:
                raise ValueError(f"scene option {name} must be (min, max) with 0 <= min <= max, got {(lo, hi)}")
        if self.lanes_per_direction[0] < 1:
            raise ValueError(f"lanes_per_direction must be >= 1, got {self.lanes_per_direction}")
        if self.placement_range <= 0:
            raise ValueError(f"placement_range must be > 0 m, got {self.placement_range}")
        unknown = [name for name, _ in self.lightings if name not in LIGHTINGS]
        if unknown:
            raise ValueError(f"unknown lightings {unknown}; choose from {sorted(LIGHTINGS)}")

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_mapping(cls, mapping) -> "SceneOptions":
        if mapping is None:
            return cls()
        if isinstance(mapping, SceneOptions):
            return mapping
        known = cls.__dataclass_fields__
        unknown = [k for k in mapping if k not in known]
        if unknown:
            raise ValueError(f"unknown scene options {unknown}; known: {sorted(known)}")
        def freeze(v):  # lists (also OmegaConf's ListConfig) -> tuples, so options hash and compare
            return tuple(freeze(x) for x in v) if isinstance(v, Sequence) and not isinstance(v, str) else v

        return cls(**{k: freeze(v) for k, v in mapping.items()})


# ----------------------------------------------------------------------------- roads


@dataclass
class Road:
    """A road along a centreline polyline; lanes to the right drive along it, lanes to the left against."""

    points: np.ndarray  # [n, 2] centreline
    lanes_right: int
    lanes_left: int
    lane_width: float
    parking_right: float = 0.0  # m of parking strip beyond the lanes
    parking_left: float = 0.0
    sidewalk: float = 3.0
    s: np.ndarray = field(init=False)

    def __post_init__(self):
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self._s_list = self.s.tolist()
        self._pts_list = np.asarray(self.points, dtype=np.float64).tolist()

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def right_edge(self) -> float:
        return self.lanes_right * self.lane_width + self.parking_right

    @property
    def left_edge(self) -> float:
        return self.lanes_left * self.lane_width + self.parking_left

    def edge(self, side: int) -> float:
        """Distance of the kerb on `side` (+1 left, -1 right) from the centreline."""
        return self.left_edge if side > 0 else self.right_edge

    def parking(self, side: int) -> float:
        """Width of the parking strip on `side` (+1 left, -1 right)."""
        return self.parking_left if side > 0 else self.parking_right

    def frame(self, s):
        """Point [.., 2], unit tangent and left normal at arc length(s) s."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.points) - 2)
        t = (s - self.s[i]) / (self.s[i + 1] - self.s[i])
        a, b = self.points[i], self.points[i + 1]
        point = a + (b - a) * np.asarray(t)[..., None]
        tangent = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
        normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
        return point, tangent, normal

    def at(self, s: float, lateral: float):
        """(x, y) and heading of the point `lateral` m left of the centreline at arc length s."""
        # Plain floats: this runs for every placement attempt, numpy's per-call cost dominates.
        s = min(max(float(s), 0.0), self.length)
        i = min(max(bisect.bisect_right(self._s_list, s) - 1, 0), len(self._s_list) - 2)
        (ax, ay), (bx, by) = self._pts_list[i], self._pts_list[i + 1]
        seg = self._s_list[i + 1] - self._s_list[i]
        t = (s - self._s_list[i]) / seg
        tx, ty = (bx - ax) / seg, (by - ay) / seg
        return (ax + (bx - ax) * t - ty * lateral, ay + (by - ay) * t + tx * lateral), math.atan2(ty, tx)

    def strip(self, lat_a: float, lat_b: float, s0: float = 0.0, s1: float | None = None) -> list:
        """Quads [4, 2] covering lateral offsets lat_a..lat_b between arc lengths s0 and s1."""
        s1 = self.length if s1 is None else s1
        inner = self.s[(self.s > s0) & (self.s < s1)]
        ss = np.concatenate([[s0], inner, [s1]])
        p, _, n = self.frame(ss)
        a, b = p + n * lat_a, p + n * lat_b
        return [np.stack([a[i], a[i + 1], b[i + 1], b[i]]) for i in range(len(ss) - 1)]

    def project(self, xy) -> float:
        """Arc length of the centreline point closest to xy."""
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        t = np.clip(((np.asarray(xy) - a) * ab).sum(1) / (ab * ab).sum(1), 0.0, 1.0)
        dist = np.linalg.norm(a + ab * t[:, None] - xy, axis=1)
        i = int(np.argmin(dist))
        return float(self.s[i] + t[i] * (self.s[i + 1] - self.s[i]))

    def pieces(self, lat_a: float, lat_b: float, s0: np.ndarray, s1: np.ndarray) -> list:
        """One chord quad [4, 2] per interval [s0, s1] (short intervals: dashes, line pieces)."""
        pa, _, na = self.frame(s0)
        pb, _, nb = self.frame(s1)
        quads = np.stack([pa + na * lat_a, pb + nb * lat_a, pb + nb * lat_b, pa + na * lat_b], axis=1)
        return list(quads)

    def quads(self) -> list:
        return self.strip(-self.right_edge, self.left_edge)


def _straight(start, direction, length) -> np.ndarray:
    d = np.asarray(direction, dtype=np.float64)
    return np.stack([np.asarray(start, dtype=np.float64), np.asarray(start) + d * length])


def _curve(rng, half_length) -> np.ndarray:
    """Straight, then an arc (turning left or right), then straight; the arc starts near x = 0."""
    radius = rng.uniform(25.0, 80.0)
    angle = math.radians(rng.uniform(45.0, 110.0)) * (1 if rng.random() < 0.5 else -1)
    start = rng.uniform(-35.0, 15.0)
    pts = [[-half_length, 0.0], [start, 0.0]]
    steps = max(int(abs(angle) * radius / 3.0), 2)  # about 3 m chords
    for k in range(1, steps + 1):
        a = angle * k / steps
        pts.append([start + radius * math.sin(abs(a)), math.copysign(radius * (1 - math.cos(a)), angle)])
    end = np.array(pts[-1])
    heading = np.array([math.cos(angle), math.sin(angle)])
    pts.append(end + heading * half_length)
    return np.asarray(pts)


# ----------------------------------------------------------------------------- overlap tests


def quads_overlap(quad: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Separating-axis test of a convex quad [4, 2] against convex quads [N, 4, 2] -> bool [N]."""
    if len(others) == 0:
        return np.zeros(0, dtype=bool)
    both = np.concatenate([np.broadcast_to(quad, others.shape), others], axis=1)  # [N, 8, 2]
    own_edges = np.broadcast_to(quad[[1, 2, 3, 0]] - quad, others.shape)
    edges = np.concatenate([own_edges, others[:, [1, 2, 3, 0]] - others], axis=1)  # [N, 8, 2]
    axes = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # [N, 8, 2]
    proj_a = np.einsum("nkd,njd->nkj", axes, both[:, :4])  # [N, 8 axes, 4]
    proj_b = np.einsum("nkd,njd->nkj", axes, both[:, 4:])
    separated = (proj_a.max(-1) < proj_b.min(-1)) | (proj_b.max(-1) < proj_a.min(-1))
    return ~separated.any(axis=1)


class Placer:
    """Accepts object footprints that overlap nothing placed before (nor the road when asked)."""

    def __init__(self, road_quads: list, ego_xy, range_m: float):
        self.road = np.stack(road_quads) if road_quads else np.zeros((0, 4, 2))
        self.road_centres, self.road_radii = self._circles(self.road)
        self.placed = np.zeros((0, 4, 2))
        self.centres, self.radii = np.zeros((0, 2)), np.zeros(0)
        self.ego = np.asarray(ego_xy, dtype=np.float64)
        self.range = range_m

    @staticmethod
    def _circles(quads):
        centres = quads.mean(axis=1)
        return centres, np.linalg.norm(quads - centres[:, None], axis=2).max(axis=1)

    @staticmethod
    def _hits(quad, radius, quads, centres, radii) -> bool:
        # Bounding circles first: the exact test runs only on the few quads nearby.
        cx, cy = quad.mean(axis=0)
        near = np.hypot(centres[:, 0] - cx, centres[:, 1] - cy) < radii + radius
        return bool(near.any() and quads_overlap(quad, quads[near]).any())

    def reserve(self, quad):
        quad = np.asarray(quad, dtype=np.float64)[None]
        centre, radius = self._circles(quad)
        self.placed = np.concatenate([self.placed, quad])
        self.centres = np.concatenate([self.centres, centre])
        self.radii = np.concatenate([self.radii, radius])

    def try_place(self, center, length, width, yaw, margin=0.3, off_road=False, limit_range=True) -> bool:
        if limit_range and math.hypot(center[0] - self.ego[0], center[1] - self.ego[1]) > self.range:
            return False
        footprint = box_footprint(center, length, width, yaw)
        half_diagonal = 0.5 * math.hypot(length, width)
        if margin:
            quad = box_footprint(center, length + 2 * margin, width + 2 * margin, yaw)
            radius = 0.5 * math.hypot(length + 2 * margin, width + 2 * margin)
        else:
            quad, radius = footprint, half_diagonal
        if self._hits(quad, radius, self.placed, self.centres, self.radii):
            return False
        if off_road and self._hits(footprint, half_diagonal, self.road, self.road_centres, self.road_radii):
            return False
        self.reserve(footprint)
        return True


# ----------------------------------------------------------------------------- the world


@dataclass
class World:
    """A scene in the frame of the ego at its first pose, and the ego's lane for later poses."""

    scene: Scene
    ego_lane: Road  # in the same frame; the ego drives along it from arc length ego_s
    ego_s: float

    def ego_pose(self, distance: float) -> tuple[float, float, float]:
        """Ego pose (x, y, yaw) after driving `distance` m along its lane."""
        (x, y), yaw = self.ego_lane.at(self.ego_s + distance, 0.0)
        return x, y, yaw


PLOT_COLOURS = ((95, 115, 65), (120, 105, 80), (140, 140, 130), (80, 100, 55))  # lawn, gravel, paving, dark lawn


def _ground_colour(rng, base, spread=10.0):
    return tuple(float(v) for v in np.clip(np.asarray(base) * rng.uniform(0.85, 1.15) + rng.normal(0, spread, 3), 0, 255))


def _count(rng, bounds) -> int:
    return int(rng.integers(bounds[0], bounds[1] + 1))


def _pick_side(rng, road: Road) -> tuple[int, float]:
    """A side of `road` at random: (+1 left or -1 right, distance of that side's kerb from the centreline)."""
    side = 1 if rng.random() < 0.5 else -1
    return side, road.edge(side)


def generate_world(rng: np.random.Generator, options: SceneOptions = SceneOptions(), path_length: float = 0.0) -> World:
    """A random street world around an ego car; `path_length` m of its lane ahead are kept free.

    Stages, in the order they draw from `rng` (the order fixes every world and every cached
    dataset: tests/test_simscenes_pinned.py pins them): roads, ego pose, ground, objects, lighting.
    """
    reach = options.placement_range + path_length + 40.0  # roads extend beyond every object
    layout, roads = _roads(rng, options, reach)
    ego = _ego_start(rng, layout, roads[0], reach, options.lane_width)
    ground, drivable, lot_slots = _ground(rng, roads, options)
    objects = _objects(rng, roads, ego, drivable, lot_slots, options, path_length)
    name, lighting = _lighting(rng, options)
    scene = Scene(
        ground=ground,
        drivable=drivable,
        objects=objects,
        lighting=lighting,
        base_colour=_ground_colour(rng, PLOT_COLOURS[rng.integers(len(PLOT_COLOURS))]),
        description={"layout": layout, "lanes": [roads[0].lanes_right, roads[0].lanes_left], "lighting": name,
                     "ego_lane": ego.lane},
    )
    return _in_ego_frame(scene, roads[0], ego, options.lane_width)


# ----------------------------------------------------------------------------- stage 1: roads


def _new_road(rng, points, options: SceneOptions) -> Road:
    """A road along `points` with random lane counts, parking strips and sidewalk width."""
    lanes = rng.integers(options.lanes_per_direction[0], options.lanes_per_direction[1] + 1, size=2)
    parking = [2.5 if rng.random() < 0.4 else 0.0 for _ in range(2)]
    return Road(points, int(lanes[0]), int(lanes[1]), options.lane_width, parking[0], parking[1],
                float(rng.uniform(2.0, 4.5)))


def _roads(rng, options: SceneOptions, reach: float) -> tuple[str, list[Road]]:
    """The layout and its roads in the road frame; roads[0] is the main road (along +x near the origin)."""
    layout = options.layouts[rng.integers(len(options.layouts))]
    points = _curve(rng, reach) if layout == "curve" else _straight([-reach, 0.0], [1.0, 0.0], 2 * reach)
    main = _new_road(rng, points, options)
    roads = [main]
    if layout in ("crossing", "t_junction"):
        xc = float(rng.uniform(-35.0, 35.0))
        angle = math.radians(90.0 + rng.uniform(-20.0, 20.0))
        d = np.array([math.cos(angle), math.sin(angle)])
        if layout == "crossing":
            roads.append(_new_road(rng, _straight(np.array([xc, 0.0]) - d * reach, d, 2 * reach), options))
        else:  # the side road starts at the main road's kerb
            side, edge = _pick_side(rng, main)
            roads.append(_new_road(rng, _straight(np.array([xc, 0.0]) + d * side * edge * 0.5, d * side, reach), options))
    return layout, roads


# ----------------------------------------------------------------------------- stage 2: ego pose


@dataclass(frozen=True)
class EgoStart:
    """Where the ego starts, in the road frame: in a right-hand lane of the main road."""

    lane: int  # right-hand lane index, 0 next to the centreline
    lateral: float  # m left of the main road's centreline (< 0: a right-hand lane)
    s: float  # arc length along the main road
    xy: tuple[float, float]
    yaw: float  # rad: the lane's heading and a small random deviation


def _ego_start(rng, layout: str, main: Road, reach: float, lane_width: float) -> EgoStart:
    lane = int(rng.integers(main.lanes_right))
    lateral = -(lane + 0.5) * lane_width
    # Near the road frame's origin; on a curve, where its arc begins.
    s = float(main.length / 2 + rng.uniform(-25.0, 10.0)) if layout != "curve" else float(reach + rng.uniform(-30, 20))
    xy, yaw = main.at(s, lateral)
    yaw += math.radians(rng.normal(0.0, 1.5))
    return EgoStart(lane, lateral, s, xy, yaw)


def _in_ego_frame(scene: Scene, main: Road, ego: EgoStart, lane_width: float) -> World:
    """The world in the frame of the ego at its start, with its lane to drive along."""
    ex, ey = ego.xy
    centre, _, normal = main.frame(main.s)
    c, s = math.cos(ego.yaw), math.sin(ego.yaw)
    lane_pts = (centre + normal * ego.lateral - [ex, ey]) @ np.array([[c, s], [-s, c]]).T  # ego frame
    lane = Road(lane_pts, 1, 1, lane_width)
    return World(scene=scene.transformed(ex, ey, ego.yaw), ego_lane=lane, ego_s=lane.project([0.0, 0.0]))


# ----------------------------------------------------------------------------- stage 3: ground


def _ground(rng, roads: list[Road], options: SceneOptions) -> tuple[list, list, list]:
    """Ground quads in drawing order, drivable quads, and the car park's bays (maybe none).

    Drawing order: plots, car park, sidewalks, roads, markings. Drivable: car park and roads.
    """
    asphalt = _ground_colour(rng, (78, 78, 82), 4)
    ground = _plots(rng, roads)
    lot_quads, lot_slots = _parking_lot(rng, roads, options)
    ground += [(q, _ground_colour(rng, (90, 90, 92), 4)) for q in lot_quads]
    drivable = list(lot_quads)
    sidewalk_colour = _ground_colour(rng, (160, 158, 150), 6)
    for road in roads:
        ground += [(q, sidewalk_colour) for q in road.strip(road.left_edge, road.left_edge + road.sidewalk)]
        ground += [(q, sidewalk_colour) for q in road.strip(-road.right_edge - road.sidewalk, -road.right_edge)]
    for road in roads:
        quads = road.quads()
        ground += [(q, asphalt) for q in quads]
        drivable += quads
    ground += _markings(rng, roads)
    return ground, drivable, lot_slots


def _plots(rng, roads: list[Road]) -> list:
    """Patches of lawn, gravel and paving beside the sidewalks, both sides of every road."""
    ground = []
    for road in roads:
        for side in (1, -1):
            lat0 = side * (road.edge(side) + road.sidewalk)
            s = 0.0
            while s < road.length:
                ds = float(rng.uniform(10.0, 35.0))
                depth = float(rng.uniform(8.0, 30.0))
                colour = _ground_colour(rng, PLOT_COLOURS[rng.integers(len(PLOT_COLOURS))])
                ground += [(q, colour) for q in road.strip(lat0, lat0 + side * depth, s, min(s + ds, road.length))]
                s += ds + float(rng.uniform(0.0, 8.0))
    return ground


# ----------------------------------------------------------------------------- stage 4: objects


def _objects(rng, roads: list[Road], ego: EgoStart, drivable: list, lot_slots: list, options: SceneOptions,
             path_length: float) -> list[SceneObject]:
    """Vehicles (the car park's first), pedestrians, barriers, cones, poles, trees, buildings."""
    street = _Street(rng, roads, ego, drivable, options, path_length)
    n_vehicles = _count(rng, options.vehicles)
    in_lot = 0
    for (x, y), heading in lot_slots[:n_vehicles]:  # the car park's cars count among the vehicles
        in_lot += street.add("car", (x, y), heading, sample_size("car", rng), margin=0.2, limit_range=False)
    street.place(n_vehicles - in_lot, street.vehicle, attempts=6)
    street.place(_count(rng, options.pedestrians), partial(street.on_sidewalk, "pedestrian", 0.1, 0.9, 0.2, math.pi))
    street.place(_count(rng, options.barriers), partial(street.at_road_edge, "barrier"))
    street.place(_count(rng, options.cones), partial(street.at_road_edge, "traffic_cone"))
    street.place(_count(rng, options.poles), partial(street.on_sidewalk, "pole", 0.05, 0.2, 0.05))
    street.place(_count(rng, options.trees), partial(street.on_sidewalk, "tree", 0.5, 0.9, 0.0))
    street.place(_count(rng, options.buildings), street.building)
    return street.objects


class _Street:
    """The object stage's state: the roads, the free space left (a Placer) and the objects placed.

    Each candidate method draws one random object -> (cls, centre, yaw, size, try_place kwargs).
    """

    def __init__(self, rng, roads: list[Road], ego: EgoStart, drivable: list, options: SceneOptions,
                 path_length: float):
        self.rng, self.roads, self.options = rng, roads, options
        self.objects: list[SceneObject] = []
        classes, weights = zip(*VEHICLE_MIX.items())
        self.vehicle_classes, self.vehicle_p = classes, np.asarray(weights) / np.sum(weights)
        ex, ey = ego.xy
        self.placer = Placer(drivable, (ex, ey), options.placement_range)
        self.placer.reserve(box_footprint(np.array([ex, ey]) + 1.2 * np.array([math.cos(ego.yaw), math.sin(ego.yaw)]),
                                          EGO_SIZE[0] + 1.0, EGO_SIZE[1] + 0.6, ego.yaw))
        for ds in np.arange(3.0, path_length + 8.0, 4.0) if path_length > 0 else []:  # the ego's path ahead
            (px, py), pyaw = roads[0].at(ego.s + ds, ego.lateral)
            self.placer.reserve(box_footprint((px, py), 5.0, EGO_SIZE[1] + 0.6, pyaw))
        # Arc length of each road's point closest to the ego (1 m samples): objects go around it.
        self.closest_s = []
        for road in roads:
            ss = np.arange(0.0, road.length, 1.0)
            self.closest_s.append(float(ss[np.argmin(np.linalg.norm(road.frame(ss)[0] - [ex, ey], axis=1))]))

    def add(self, cls, center, yaw, size, **kw) -> bool:
        if self.placer.try_place(center, size[0], size[1], yaw, **kw):
            self.objects.append(SceneObject(cls, (float(center[0]), float(center[1])), float(yaw), size,
                                            sample_colour(cls, self.rng)))
            return True
        return False

    def place(self, count: int, candidate, attempts: int = 4) -> None:
        """Try `candidate()` until `count` objects are placed, at most count * attempts times."""
        placed = 0
        for _ in range(count * attempts):
            if placed >= count:
                break
            cls, centre, yaw, size, kw = candidate()
            placed += self.add(cls, centre, yaw, size, **kw)

    def random_road(self) -> tuple[Road, int]:
        k = self.rng.integers(len(self.roads))
        return self.roads[k], k

    def near_s(self, k: int) -> float:
        """An arc length on road k within placement range of the point closest to the ego."""
        return self.closest_s[k] + float(self.rng.uniform(-1.0, 1.0)) * self.options.placement_range

    def vehicle(self):
        rng, lw = self.rng, self.options.lane_width
        cls = self.vehicle_classes[rng.choice(len(self.vehicle_classes), p=self.vehicle_p)]
        size = sample_size(cls, rng)
        road, k = self.random_road()
        s = self.near_s(k)
        if rng.random() < self.options.parked_share:
            # Its own draw of a side (integers(2), not _pick_side's random()): the pinned worlds use it.
            side = (1, -1)[rng.integers(2)]
            edge, parking = side * road.edge(side), road.parking(side)
            # On the parking strip, or without one in the outer lane against the kerb.
            lateral = edge - side * (parking / 2 if parking else size[1] / 2 + 0.3)
            (x, y), heading = road.at(s, lateral)
            heading += math.pi * (side > 0) + rng.normal(0.0, 0.05)
        else:
            if rng.random() < 0.5:
                lane = int(rng.integers(road.lanes_right))
                lateral, flip = -(lane + 0.5) * lw, 0.0
            else:
                lane = int(rng.integers(road.lanes_left))
                lateral, flip = (lane + 0.5) * lw, math.pi
            (x, y), heading = road.at(s, lateral + rng.normal(0.0, 0.25))
            heading += flip + rng.normal(0.0, 0.04)
        return cls, (x, y), heading, size, {}

    def on_sidewalk(self, cls, frac_lo, frac_hi, margin, turn=0.0):
        """On a sidewalk, between fractions frac_lo..frac_hi of its width from the kerb."""
        rng = self.rng
        road, k = self.random_road()
        side, edge = _pick_side(rng, road)
        (x, y), heading = road.at(self.near_s(k), side * (edge + road.sidewalk * rng.uniform(frac_lo, frac_hi)))
        return cls, (x, y), heading + rng.uniform(-turn, turn), sample_size(cls, rng), {"margin": margin}

    def at_road_edge(self, cls):
        """On the road just inside the kerb, as around road works; some barriers turned across."""
        rng = self.rng
        road, k = self.random_road()
        side, edge = _pick_side(rng, road)
        (x, y), heading = road.at(self.near_s(k), side * (edge - rng.uniform(0.3, 1.5)))
        turn = math.pi / 2 if cls == "barrier" and rng.random() < 0.3 else 0.0
        return cls, (x, y), heading + turn, sample_size(cls, rng), {"margin": 0.1}

    def building(self):
        """Set back behind a sidewalk, off every road; buildings may stand beyond the placement range."""
        rng = self.rng
        road, k = self.random_road()
        side, edge = _pick_side(rng, road)
        size = sample_size("building", rng)
        setback = rng.uniform(1.0, 10.0)
        (x, y), heading = road.at(self.near_s(k), side * (edge + road.sidewalk + setback + size[1] / 2))
        return "building", (x, y), heading, size, {"margin": 0.5, "off_road": True, "limit_range": False}


# ----------------------------------------------------------------------------- ground details


def _markings(rng, roads: list) -> list:
    """Lane markings as thin ground quads; none inside another road (the junction box)."""
    white, yellow = (225, 225, 220), (225, 190, 60)
    width = 0.15
    out = []
    for r, road in enumerate(roads):
        others = [q for k, other in enumerate(roads) if k != r for q in other.quads()]

        def keep(quads):
            if not others or not quads:
                return quads
            c = np.stack(quads).mean(axis=1)
            inside = np.zeros(len(quads), dtype=bool)
            for o in others:
                inside |= points_in_polygon(c[:, 0], c[:, 1], o)
            return [q for q, k in zip(quads, inside) if not k]

        lines = []  # (lateral, dashed, colour)
        lines.append((0.0, bool(rng.random() < 0.3), yellow if rng.random() < 0.5 else white))
        lines += [(-(k * road.lane_width), True, white) for k in range(1, road.lanes_right)]
        lines += [(k * road.lane_width, True, white) for k in range(1, road.lanes_left)]
        lines += [(-road.lanes_right * road.lane_width + 0.2, False, white),
                  (road.lanes_left * road.lane_width - 0.2, False, white)]
        for lateral, dashed, colour in lines:
            lat_a, lat_b = lateral - width / 2, lateral + width / 2
            if dashed:  # 3 m dashes every 9 m
                starts = np.arange(0.0, road.length - 3.0, 9.0)
                quads = road.pieces(lat_a, lat_b, starts, starts + 3.0)
            elif others or len(road.points) > 2:  # 6 m pieces: they follow curves, skip the junction
                starts = np.arange(0.0, road.length, 6.0)
                quads = road.pieces(lat_a, lat_b, starts, np.minimum(starts + 6.0, road.length))
            else:
                quads = road.strip(lat_a, lat_b)
            out += [(q, colour) for q in keep(quads)]
    return out


def _parking_lot(rng, roads, options):
    """Sometimes a car park beside the main road (drivable): a row of bays at right angles.

    Returns (quads [4, 2] of the lot, bays [((x, y), heading)] to put cars in).
    """
    if rng.random() > 0.3:
        return [], []
    road = roads[0]
    side, edge = _pick_side(rng, road)
    bays = int(rng.integers(4, 12))
    s0 = road.length / 2 + rng.uniform(-options.placement_range * 0.6, options.placement_range * 0.4)
    lat0 = side * (edge + road.sidewalk)
    quads = road.strip(lat0, lat0 + side * 8.0, s0 - 2.0, s0 + bays * 2.8)
    slots = []
    for k in range(bays):
        if rng.random() < 0.35:
            continue
        (x, y), heading = road.at(s0 + k * 2.8, lat0 + side * 4.0)
        slots.append(((x, y), heading + math.pi / 2 + (math.pi if rng.random() < 0.5 else 0.0)))
    return quads, slots


def _lighting(rng, options: SceneOptions) -> tuple[str, Lighting]:
    names, weights = zip(*options.lightings)
    weights = np.asarray(weights, dtype=np.float64)
    name = names[rng.choice(len(names), p=weights / weights.sum())]
    base = LIGHTINGS[name]
    azimuth = rng.uniform(-math.pi, math.pi)
    sun = np.asarray(base.sun)
    horiz = np.linalg.norm(sun[:2])
    return name, replace(
        base,
        sun=(float(horiz * math.cos(azimuth)), float(horiz * math.sin(azimuth)), float(sun[2])),
        exposure=float(base.exposure * rng.uniform(0.85, 1.15)),
    )
