"""Labels of the real keyframe with hand-placed annotations: cells, orientation, filters, map expansion."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from helpers import FIXTURE, KEYFRAME, make_dataroot
from lara.data.bev import NO_VEHICLE
from lara.data.nuscenes import NuScenesDataModule
from lara.geometry import BevGrid, matrix_to_quaternion, quaternion_to_matrix, rotation_z, yaw_of_rotation

GRID = BevGrid(-25.0, 25.0, -25.0, 25.0, 0.5)  # cell (i, j) centre: (-24.75 + 0.5 i, -24.75 + 0.5 j)
LIDAR_POSE = "9d9bf11fb0e144c8b446d54a8a00184f"  # ego pose of the keyframe's LIDAR_TOP record


def lidar_pose():
    pose = next(p for p in json.loads((FIXTURE / "v1.0-mini" / "ego_pose.json").read_text()) if p["token"] == LIDAR_POSE)
    return np.array(pose["translation"]), yaw_of_rotation(quaternion_to_matrix(pose["rotation"]))


def to_global(xy_ego, yaw_ego):
    """A point and heading given in the label frame -> global translation and quaternion."""
    t, yaw = lidar_pose()
    xy = rotation_z(yaw)[:2, :2] @ np.asarray(xy_ego, dtype=float) + t[:2]
    return [float(xy[0]), float(xy[1]), 0.8], matrix_to_quaternion(rotation_z(yaw + yaw_ego)).tolist()


# (name, category, centre in the label frame (m), heading in the label frame, visibility token)
BOXES = [
    ("ahead", "vehicle.car", (10.0, 0.0), 0.0, "4"),
    ("left_faint", "vehicle.car", (0.0, 5.0), math.pi / 2, "1"),
    ("behind_ambulance", "vehicle.emergency.ambulance", (-10.0, 0.0), 0.0, "3"),
    ("pedestrian", "human.pedestrian.adult", (0.0, -5.0), 0.0, "4"),
]
# Cells of each 4 m x 2 m box (length along its heading): rows along +x, columns along +y.
CELLS = {
    "ahead": (slice(66, 74), slice(48, 52)),  # x in [8, 12], y in [-1, 1]
    "left_faint": (slice(48, 52), slice(56, 64)),  # x in [-1, 1], y in [3, 7]
    "behind_ambulance": (slice(26, 34), slice(48, 52)),  # x in [-12, -8]
}


@pytest.fixture(scope="module")
def annotated_root(tmp_path_factory):
    root = make_dataroot(tmp_path_factory.mktemp("annotated"))
    tables = root / "v1.0-mini"
    categories = {c["name"]: c["token"] for c in json.loads((tables / "category.json").read_text())}
    instances = json.loads((tables / "instance.json").read_text())
    annotations = []
    for name, category, xy, yaw, vis in BOXES:
        translation, rotation = to_global(xy, yaw)
        instances.append({"token": f"inst-{name}", "category_token": categories[category], "nbr_annotations": 1,
                          "first_annotation_token": f"ann-{name}", "last_annotation_token": f"ann-{name}"})
        annotations.append({"token": f"ann-{name}", "sample_token": KEYFRAME, "instance_token": f"inst-{name}",
                            "visibility_token": vis, "attribute_tokens": [], "translation": translation,
                            "size": [2.0, 4.0, 1.6], "rotation": rotation, "prev": "", "next": "",
                            "num_lidar_pts": 10, "num_radar_pts": 0})
    (tables / "instance.json").write_text(json.dumps(instances))
    (tables / "sample_annotation.json").write_text(json.dumps(annotations))
    return root


def sample_of(root, **kw):
    # CELLS are the cells whose centre is inside each box (tests/test_bev_raster.py checks the lss rule)
    kw.setdefault("box_raster", "centre")
    dm = NuScenesDataModule(dataroot=root, version="v1.0-mini", grid=GRID, batch_size=1, **kw)
    dm.prepare_data()
    return dm.dataset("train")[0]


def cells_of(mask):
    return {tuple(c) for c in np.argwhere(mask)}


def box_cells(*names):
    out = set()
    for name in names:
        rows, cols = CELLS[name]
        out |= {(i, j) for i in range(rows.start, rows.stop) for j in range(cols.start, cols.stop)}
    return out


def test_every_vehicle_lands_in_its_cells_with_forward_along_increasing_rows(annotated_root):
    sample = sample_of(annotated_root)
    vehicle = sample["bev"][0].numpy()
    # The car 10 m ahead covers rows 66..73 (x = 8..12 m), 8 x 4 = 32 cells; the pedestrian none.
    assert cells_of(vehicle) == box_cells("ahead", "left_faint", "behind_ambulance")
    vis = sample["visibility"].numpy()
    for name, token in (("ahead", 4), ("left_faint", 1), ("behind_ambulance", 3)):
        rows, cols = CELLS[name]
        assert (vis[rows, cols] == token).all(), name
    assert int((vis != NO_VEHICLE).sum()) == 3 * 32


def test_vis40_drops_exactly_the_token_1_boxes_and_keeps_their_visibility(annotated_root):
    sample = sample_of(annotated_root, min_visibility=2)
    assert cells_of(sample["bev"][0].numpy()) == box_cells("ahead", "behind_ambulance")
    rows, cols = CELLS["left_faint"]
    assert (sample["visibility"].numpy()[rows, cols] == 1).all()


def test_cvt_vehicle_class_drops_emergency_vehicles(annotated_root):
    sample = sample_of(annotated_root, include_emergency=False)
    assert cells_of(sample["bev"][0].numpy()) == box_cells("ahead", "left_faint")
    rows, cols = CELLS["behind_ambulance"]
    assert (sample["visibility"].numpy()[rows, cols] == NO_VEHICLE).all()


def test_drivable_area_comes_from_the_map_expansion_when_present(tmp_path):
    root = make_dataroot(tmp_path / "nuscenes")
    # A 20 m x 10 m drivable square ahead of the ego (x 5..25, y -5..5) with a 2 m x 2 m hole.
    square = [(5.0, -5.0), (25.0, -5.0), (25.0, 5.0), (5.0, 5.0)]
    hole = [(14.0, -1.0), (16.0, -1.0), (16.0, 1.0), (14.0, 1.0)]
    nodes, tokens = [], {}
    for k, xy in enumerate(square + hole):
        g, _ = to_global(xy, 0.0)
        nodes.append({"token": f"n{k}", "x": g[0], "y": g[1]})
    expansion = {
        "version": "1.3",
        "node": nodes,
        "polygon": [{"token": "p0", "exterior_node_tokens": ["n0", "n1", "n2", "n3"],
                     "holes": [{"node_tokens": ["n4", "n5", "n6", "n7"]}]}],
        "drivable_area": [{"token": "d0", "polygon_tokens": ["p0"]}],
    }
    (root / "maps" / "expansion").mkdir()
    (root / "maps" / "expansion" / "singapore-onenorth.json").write_text(json.dumps(expansion))
    sample = sample_of(root, tasks=["drivable"])
    drivable = sample["bev"][0].numpy()
    expected = np.zeros(GRID.shape, dtype=bool)
    expected[60:100, 40:60] = True  # x in [5, 25) -> rows 60..99 (the grid ends at 25 m), y in [-5, 5] -> cols 40..59
    expected[78:82, 48:52] = False  # the hole: x 14..16 -> rows 78..81, y -1..1 -> cols 48..51
    assert cells_of(drivable) == cells_of(expected)
