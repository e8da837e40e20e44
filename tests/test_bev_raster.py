"""The two box rules of lara.data.bev against direct computations written here, independently.

"lss" must give exactly what the official pipeline (Lift-Splat `get_binimg`, LaRa, CVT) gives:
round each bottom corner's (p - grid min) / resolution to an integer, then cv2.fillPoly.
"centre" must give the cells whose centre lies strictly inside the box.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from lara.data.bev import NO_VEHICLE, BoxLabel, box_footprint, vehicle_labels
from lara.data.nuscenes.labels import vehicle_planes
from lara.geometry import BevGrid

# (centre x, centre y, length, width): off-grid centres, car-, van- and truck-sized
BOXES = [(3.13, -2.71, 4.6, 1.9), (-7.4, 5.05, 5.2, 2.1), (11.0, 8.3, 4.0, 2.0), (-12.63, -9.9, 10.3, 2.5)]


def corners(cx, cy, length, width, yaw_deg):
    """The 4 bottom corners [4, 2], written out (not lara's box_footprint)."""
    a = math.radians(yaw_deg)
    fwd = np.array([math.cos(a), math.sin(a)]) * length / 2
    left = np.array([-math.sin(a), math.cos(a)]) * width / 2
    c = np.array([cx, cy])
    return np.stack([c + fwd + left, c - fwd + left, c - fwd - left, c + fwd - left])


def lss_reference(boxes, grid_min, res, shape):
    """Lift-Splat's get_binimg, one cv2.fillPoly per box on an [X, Y] image."""
    img = np.zeros(shape, dtype=np.uint8)
    for pts in boxes:
        pts = np.round((pts - np.asarray(grid_min)) / res).astype(np.int32)
        pts[:, [1, 0]] = pts[:, [0, 1]]  # cv2 points are (column = y index, row = x index)
        cv2.fillPoly(img, [pts], 1)
    return img


def centre_reference(boxes, grid_min, res, shape, yaws_deg, specs):
    """Cells whose centre, in the box's own frame, lies within its half-length and half-width."""
    xs = grid_min[0] + (np.arange(shape[0]) + 0.5) * res
    ys = grid_min[1] + (np.arange(shape[1]) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    img = np.zeros(shape, dtype=np.uint8)
    for (cx, cy, length, width), yaw in zip(specs, yaws_deg):
        a = math.radians(yaw)
        along = (gx - cx) * math.cos(a) + (gy - cy) * math.sin(a)
        across = -(gx - cx) * math.sin(a) + (gy - cy) * math.cos(a)
        img |= ((np.abs(along) < length / 2) & (np.abs(across) < width / 2)).astype(np.uint8)
    return img


@pytest.mark.parametrize("resolution", [0.5, 0.25])
@pytest.mark.parametrize("yaw_deg", [0, 30, 45])
def test_lss_rule_is_the_official_fillpoly(resolution, yaw_deg):
    grid = BevGrid(-20.0, 20.0, -15.0, 15.0, resolution)
    boxes = [BoxLabel(box_footprint((cx, cy), l, w, math.radians(yaw_deg)), 4) for cx, cy, l, w in BOXES]
    vehicle, visibility = vehicle_labels(boxes, grid, box_raster="lss")
    want = lss_reference([corners(*b, yaw_deg) for b in BOXES], (grid.x_min, grid.y_min), resolution, grid.shape)
    assert want.sum() > 4 * 16 / resolution  # the boxes are in the grid
    np.testing.assert_array_equal(vehicle, want)
    np.testing.assert_array_equal(visibility != NO_VEHICLE, want.astype(bool))


@pytest.mark.parametrize("resolution", [0.5, 0.25])
@pytest.mark.parametrize("yaw_deg", [0, 30, 45])
def test_centre_rule_is_the_cells_whose_centre_is_inside(resolution, yaw_deg):
    grid = BevGrid(-20.0, 20.0, -15.0, 15.0, resolution)
    boxes = [BoxLabel(box_footprint((cx, cy), l, w, math.radians(yaw_deg)), 4) for cx, cy, l, w in BOXES]
    vehicle, _ = vehicle_labels(boxes, grid, box_raster="centre")
    want = centre_reference(None, (grid.x_min, grid.y_min), resolution, grid.shape, [yaw_deg] * len(BOXES), BOXES)
    np.testing.assert_array_equal(vehicle, want)


def test_grid_aligned_box_cells_per_rule():
    """A 4 m x 2 m box on cell borders of a 0.5 m grid: 8 x 4 cells (centre), 9 x 5 shifted (lss)."""
    grid = BevGrid(-10.0, 10.0, -10.0, 10.0, 0.5)
    box = [BoxLabel(box_footprint((1.0, 1.0), 4.0, 2.0, 0.0), 3)]
    centre, _ = vehicle_labels(box, grid, box_raster="centre")
    lss, _ = vehicle_labels(box, grid, box_raster="lss")
    # x from -1 to 3 m = cells 18..25 (centre rule), corner indices 18 and 26 inclusive (lss)
    assert np.argwhere(centre).min(0).tolist() == [18, 20] and np.argwhere(centre).max(0).tolist() == [25, 23]
    assert np.argwhere(lss).min(0).tolist() == [18, 20] and np.argwhere(lss).max(0).tolist() == [26, 24]
    assert (centre.sum(), lss.sum()) == (32, 45)


def test_visibility_map_later_boxes_overwrite_under_lss():
    grid = BevGrid(-10.0, 10.0, -10.0, 10.0, 0.5)
    first = BoxLabel(box_footprint((0.0, 0.0), 4.0, 2.0, 0.0), 1)
    second = BoxLabel(box_footprint((1.5, 0.0), 4.0, 2.0, 0.0), 4)
    vehicle, visibility = vehicle_labels([first, second], grid, min_visibility=2, box_raster="lss")
    alone = lss_reference([corners(1.5, 0.0, 4.0, 2.0, 0)], (grid.x_min, grid.y_min), 0.5, grid.shape)
    np.testing.assert_array_equal(vehicle, alone)  # token 1 left out of the target
    assert (visibility[alone.astype(bool)] == 4).all()
    assert ((visibility == 1).sum(), (visibility == 4).sum()) == (3 * 5, alone.sum())


def test_vehicle_planes_follow_the_rule():
    grid = BevGrid(-10.0, 10.0, -10.0, 10.0, 0.25)
    boxes = [BoxLabel(box_footprint((2.2, -1.3), 4.5, 1.8, 0.6), 2), BoxLabel(box_footprint((-3.0, 4.0), 5.0, 2.0, 2.0), 4)]
    for rule in ("lss", "centre"):
        planes, visibility = vehicle_planes(boxes, grid, box_raster=rule)
        for k in range(1, 5):
            np.testing.assert_array_equal(planes[k - 1], vehicle_labels(boxes, grid, k, rule)[0])
        np.testing.assert_array_equal(visibility, vehicle_labels(boxes, grid, 1, rule)[1])


def test_unknown_rule_is_refused():
    grid = BevGrid(-10.0, 10.0, -10.0, 10.0, 0.5)
    with pytest.raises(ValueError, match=r"data.box_raster='fillpoly'.*\['lss', 'centre'\]"):
        vehicle_labels([], grid, box_raster="fillpoly")
