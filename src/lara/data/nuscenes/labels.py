"""nuScenes labels in the yaw-only LIDAR_TOP ego frame: vehicle planes, visibility, drivable area.

The label frame is the ego pose of the keyframe's LIDAR_TOP sample_data with roll and pitch
removed (official LaRa / CVT / LSS). Vehicles go through lara.data.bev (the one rasteriser of
the project); the drivable area comes from the map expansion's `drivable_area` layer when
`<dataroot>/maps/expansion/<location>.json` exists, else from the v1.0 semantic-prior mask
sampled at the cell centres.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from lara.data.bev import BoxLabel, box_footprint, fill_polygon, vehicle_labels
from lara.geometry import BevGrid, quaternion_to_matrix, rotation_z, yaw_of_rotation

MAP_MASK_RESOLUTION = 0.1  # metres per pixel of the v1.0 semantic-prior PNGs (devkit MapMask)
VISIBILITY_LEVELS = (1, 2, 3, 4)


def is_vehicle(category: str, include_emergency: bool = True) -> bool:
    """The vehicle meta-class: every `vehicle.*`; CVT's variant drops `vehicle.emergency.*`."""
    if not category.startswith("vehicle."):
        return False
    return include_emergency or not category.startswith("vehicle.emergency.")


def label_frame(ego_to_global: np.ndarray) -> tuple[np.ndarray, float]:
    """(translation [3], yaw) of the yaw-only label frame of an ego pose [4, 4]."""
    return ego_to_global[:3, 3].copy(), yaw_of_rotation(ego_to_global[:3, :3])


def to_label_frame(points_xy: np.ndarray, translation: np.ndarray, yaw: float) -> np.ndarray:
    """Global (x, y) [..., 2] -> label frame: translate by -t, rotate by -yaw."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_xy, dtype=np.float64) - translation[:2]
    # R(-yaw) applied to row vectors
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def box_labels(boxes, translation: np.ndarray, yaw: float, include_emergency: bool = True) -> list[BoxLabel]:
    """Vehicle boxes (schema.Box, global) -> BoxLabel footprints in the label frame."""
    out = []
    for box in boxes:
        if not is_vehicle(box.category, include_emergency):
            continue
        centre = to_label_frame(box.translation[:2], translation, yaw)
        box_yaw = yaw_of_rotation(quaternion_to_matrix(box.rotation)) - yaw
        width, length = float(box.size[0]), float(box.size[1])
        out.append(BoxLabel(footprint=box_footprint(centre, length, width, box_yaw), visibility=box.visibility))
    return out


def vehicle_planes(boxes: list[BoxLabel], grid: BevGrid, *, box_raster: str) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle masks for every min_visibility at once, so one cache serves vis > 0 % and vis > 40 %.

    Returns (planes [4, X, Y] uint8 {0,1}: plane k-1 = vehicle_labels(boxes, grid, k, box_raster)[0], i.e. the
    vehicles with token >= k; visibility [X, Y] as vehicle_labels draws it).
    """
    _, visibility = vehicle_labels(boxes, grid, min_visibility=1, box_raster=box_raster)
    # A cell is in plane k-1 when some box with token >= k covers it, i.e. when the highest token
    # covering it is >= k: draw the boxes by increasing token (later ones overwrite) and threshold.
    highest = np.zeros(grid.shape, dtype=np.uint8)
    for box in sorted(boxes, key=lambda b: int(b.visibility)):
        fill_polygon(highest, box.footprint, grid, int(box.visibility), box_raster)
    planes = np.stack([(highest >= level) for level in VISIBILITY_LEVELS]).astype(np.uint8)
    return planes, visibility


# ----------------------------------------------------------------------------- drivable area


class MapMask:
    """A v1.0 semantic-prior PNG (255 = drivable), with the devkit's pixel convention.

    Global (x, y) metres -> pixel (col, row) = (round(x / 0.1), round(H - y / 0.1)).
    Decoding a mask takes 0.3 - 1.2 GB, so the prepare step keeps one at a time.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"map mask {self.path} is missing (named in map.json)")
        mask = cv2.imread(str(self.path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise ValueError(f"map mask {self.path} could not be decoded as a PNG")
        self.mask = mask  # [H, W] uint8

    def sample(self, points_xy: np.ndarray) -> np.ndarray:
        """{0, 1} uint8 of the mask at global points [..., 2] (0 outside the map)."""
        h, w = self.mask.shape
        col = np.round(points_xy[..., 0] / MAP_MASK_RESOLUTION).astype(np.int64)
        row = np.round(h - points_xy[..., 1] / MAP_MASK_RESOLUTION).astype(np.int64)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        out = np.zeros(points_xy.shape[:-1], dtype=np.uint8)
        out[inside] = self.mask[row[inside], col[inside]] == 255
        return out


class DrivablePolygons:
    """The map expansion's `drivable_area` layer: polygons (with holes) in global metres."""

    def __init__(self, path: Path):
        self.path = Path(path)
        try:
            with open(self.path) as fh:
                data = json.load(fh)
            nodes = {n["token"]: (n["x"], n["y"]) for n in data["node"]}
            polygons = {p["token"]: p for p in data["polygon"]}
            areas = data["drivable_area"]
        except (OSError, json.JSONDecodeError, KeyError) as err:
            raise ValueError(f"map expansion {self.path} is unreadable or lacks node/polygon/drivable_area: {err}") from err

        def ring(tokens):
            return np.array([nodes[t] for t in tokens], dtype=np.float64)

        # (exterior [K, 2], holes [[K', 2], ...], bbox [4]) per polygon
        self.polygons = []
        for area in areas:
            for token in area["polygon_tokens"]:
                poly = polygons[token]
                exterior = ring(poly["exterior_node_tokens"])
                holes = [ring(h["node_tokens"]) for h in poly.get("holes", []) if h["node_tokens"]]
                box = np.concatenate([exterior.min(axis=0), exterior.max(axis=0)])
                self.polygons.append((exterior, holes, box))

    def rasterise(self, grid: BevGrid, translation: np.ndarray, yaw: float) -> np.ndarray:
        """{0, 1} uint8 [X, Y] drivable mask in the label frame."""
        out = np.zeros(grid.shape, dtype=np.uint8)
        # Polygons whose bounding box misses the circle around the grid cannot touch it.
        reach = math.hypot(max(abs(grid.x_min), abs(grid.x_max)), max(abs(grid.y_min), abs(grid.y_max)))
        for exterior, holes, box in self.polygons:
            if (box[0] > translation[0] + reach or box[2] < translation[0] - reach
                    or box[1] > translation[1] + reach or box[3] < translation[1] - reach):
                continue
            # One polygon at a time: a hole only removes its own polygon's area.
            one = np.zeros(grid.shape, dtype=np.uint8)
            fill_polygon(one, to_label_frame(exterior, translation, yaw), grid, 1)
            for hole in holes:
                fill_polygon(one, to_label_frame(hole, translation, yaw), grid, 0)
            out |= one
        return out


def label_to_global(grid: BevGrid, translation: np.ndarray, yaw: float) -> np.ndarray:
    """Global (x, y) [X, Y, 2] of every cell centre of the label frame."""
    rot = rotation_z(yaw)[:2, :2]
    return grid.cell_centres() @ rot.T + translation[:2]


class DrivableSource:
    """Drivable area per location: the expansion when present, else the v1.0 mask."""

    def __init__(self, dataroot: Path):
        self.dataroot = Path(dataroot)
        self._key = None
        self._map = None

    def kind(self, location: str) -> str:
        return "expansion" if self._expansion_path(location).is_file() else "map_mask"

    def _expansion_path(self, location: str) -> Path:
        return self.dataroot / "maps" / "expansion" / f"{location}.json"

    def rasterise(self, grid: BevGrid, location: str, map_filename: str | None, ego_to_global: np.ndarray) -> np.ndarray:
        translation, yaw = label_frame(ego_to_global)
        if self.kind(location) == "expansion":
            key = ("expansion", location)
            if self._key != key:
                self._map, self._key = None, None  # free the previous map first
                self._map, self._key = DrivablePolygons(self._expansion_path(location)), key
            return self._map.rasterise(grid, translation, yaw)
        if map_filename is None:
            raise FileNotFoundError(
                f"no map for location {location!r}: neither {self._expansion_path(location)} nor a map.json entry"
            )
        key = ("mask", map_filename)
        if self._key != key:
            self._map, self._key = None, None
            self._map, self._key = MapMask(self.dataroot / map_filename), key
        return self._map.sample(label_to_global(grid, translation, yaw))
