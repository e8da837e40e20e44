"""Box and polygon -> BEV grid rasterisation, shared by SimScenes and nuScenes.

Two rules (`data.box_raster`), for vehicle boxes and the visibility map:
- "centre": a cell belongs to a polygon when its centre lies inside it (even-odd rule with
  half-open edges), so polygons that touch along an edge never both claim a cell and a 4 m x 2 m
  box aligned with a 0.5 m grid covers exactly 8 x 4 = 32 cells. Drivable polygons always use it.
- "lss": the official LaRa / Lift-Splat / CVT labels. Each corner's (p - grid min) / resolution
  is rounded to an integer and `cv2.fillPoly` fills the polygon, reading those integers as cell
  indices (cell centres) and including the boundary cells: half a cell shifted towards the grid
  minimum and fatter (the same 4 m x 2 m box covers 9 x 5 = 45 cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lara.geometry import BevGrid

NO_VEHICLE = 255  # visibility-map value of cells without a vehicle
BOX_RASTERS = ("lss", "centre")  # data.box_raster choices (module docstring)


def check_box_raster(rule: str) -> str:
    if rule not in BOX_RASTERS:
        raise ValueError(f"data.box_raster={rule!r} is not a box rasterisation rule; choose one of {list(BOX_RASTERS)}")
    return rule


def box_footprint(center_xy, length: float, width: float, yaw: float) -> np.ndarray:
    """The 4 bottom corners [4, 2] (metres, ego frame) of a box; length along its heading."""
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * [length / 2, width / 2]
    rot = np.array([[c, -s], [s, c]])
    return half @ rot.T + np.asarray(center_xy, dtype=np.float64)[:2]


def fill_polygon(mask: np.ndarray, polygon_xy: np.ndarray, grid: BevGrid, value=1, rule: str = "centre") -> None:
    """Set `value` in the cells of `mask` [X, Y] covered by `polygon_xy` [K, 2] (m) under `rule`."""
    if check_box_raster(rule) == "lss":
        corners = np.asarray(polygon_xy, dtype=np.float64)[:, :2]
        cells = np.round((corners - [grid.x_min, grid.y_min]) / grid.resolution).astype(np.int32)  # [K, 2] (i, j)
        cv2.fillPoly(mask, [np.ascontiguousarray(cells[:, ::-1])], int(value))  # cv2 points are (col j, row i)
        return
    poly = grid.metres_to_index(np.asarray(polygon_xy, dtype=np.float64))  # [K, 2] in (i, j)
    nx, ny = mask.shape
    lo = np.ceil(poly.min(axis=0)).astype(int)
    hi = np.floor(poly.max(axis=0)).astype(int)
    i0, j0 = max(lo[0], 0), max(lo[1], 0)
    i1, j1 = min(hi[0], nx - 1), min(hi[1], ny - 1)
    if i0 > i1 or j0 > j1:
        return
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    inside = points_in_polygon(ii.astype(np.float64), jj.astype(np.float64), poly)
    mask[i0 : i1 + 1, j0 : j1 + 1][inside] = value


def points_in_polygon(px: np.ndarray, py: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of points (px, py) against a closed polygon [K, 2]; half-open edges."""
    inside = np.zeros(px.shape, dtype=bool)
    xs, ys = poly[:, 0], poly[:, 1]
    for k in range(len(poly)):
        xa, ya, xb, yb = xs[k], ys[k], xs[k - 1], ys[k - 1]
        if ya == yb:
            continue
        crosses = (ya > py) != (yb > py)
        x_at = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < x_at)
    return inside


def rasterise_polygons(polygons, grid: BevGrid) -> np.ndarray:
    """Union of polygons (metres, ego frame) as a {0, 1} uint8 mask [X, Y]."""
    mask = np.zeros(grid.shape, dtype=np.uint8)
    for poly in polygons:
        fill_polygon(mask, poly, grid, 1)
    return mask


@dataclass(frozen=True)
class BoxLabel:
    """A vehicle box reduced to what the labels need: footprint in the label frame + visibility."""

    footprint: np.ndarray  # [4, 2] metres, ego (label) frame
    visibility: int  # nuScenes visibility token 1..4


def vehicle_labels(boxes, grid: BevGrid, min_visibility: int = 1, box_raster: str = "centre") -> tuple[np.ndarray, np.ndarray]:
    """Vehicle target and visibility map, boxes drawn with the `box_raster` rule.

    Returns (vehicle [X, Y] uint8 {0,1} from boxes with visibility >= min_visibility,
    visibility [X, Y] uint8: token of the vehicle covering the cell, NO_VEHICLE elsewhere;
    drawn for every box, later boxes overwrite earlier ones, as the official code does).
    """
    if not 1 <= int(min_visibility) <= 4:
        raise ValueError(f"min_visibility must be in 1..4 (nuScenes tokens), got {min_visibility}")
    check_box_raster(box_raster)
    vehicle = np.zeros(grid.shape, dtype=np.uint8)
    visibility = np.full(grid.shape, NO_VEHICLE, dtype=np.uint8)
    for box in boxes:
        token = int(box.visibility)
        if not 1 <= token <= 4:
            raise ValueError(f"visibility token must be in 1..4, got {token}")
        fill_polygon(visibility, box.footprint, grid, token, box_raster)
        if token >= min_visibility:
            fill_polygon(vehicle, box.footprint, grid, 1, box_raster)
    return vehicle, visibility


def visibility_token(fraction: float) -> int:
    """nuScenes visibility token of a visible fraction: 1 = 0-40 %, 2 = 40-60 %, 3 = 60-80 %, 4 = 80-100 %."""
    if fraction < 0.4:
        return 1
    if fraction < 0.6:
        return 2
    if fraction < 0.8:
        return 3
    return 4
