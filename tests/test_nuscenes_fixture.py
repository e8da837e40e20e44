"""nuScenes pipeline on the real v1.0-mini fixture (tests/helpers/nuscenes_fixture.py: where it is).

The fixture lacks sample_annotation.json; each test builds a temporary dataroot with the tables
copied, an empty annotation table added, and samples/ and maps/ linked (the fixture is never
written to).
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import torch

from helpers import FIXTURE, KEYFRAME, make_dataroot
from lara.data.batch import NUSCENES_CAMERAS, check_sample
from lara.data.bev import NO_VEHICLE
from lara.data.nuscenes import NuScenesDataModule
from lara.geometry import BevGrid, project_points, ray_directions

SETTING1 = BevGrid(-50.0, 50.0, -25.0, 25.0, 0.25)


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    """One prepared cache (Setting 1, vehicle + drivable) shared by the tests of this module."""
    root = make_dataroot(tmp_path_factory.mktemp("fixture"))
    dm = NuScenesDataModule(
        dataroot=root, version="v1.0-mini", grid=SETTING1, tasks=["vehicle", "drivable"], batch_size=1
    )
    report = dm.prepare_cache(progress=False)
    return dm, report


def calibrated(channel_filename_part: str, sample_data):
    """The calibrated_sensor record of the fixture camera whose file name contains the channel."""
    calib = {c["token"]: c for c in json.loads((FIXTURE / "v1.0-mini" / "calibrated_sensor.json").read_text())}
    for sd in sample_data:
        if f"/{channel_filename_part}/" in sd["filename"]:
            return calib[sd["calibrated_sensor_token"]]
    raise KeyError(channel_filename_part)


def test_keyframe_comes_out_with_its_six_real_images_at_224x480(prepared):
    dm, report = prepared
    ds = dm.dataset("train")
    assert len(ds) == 1
    sample = ds[0]
    check_sample(sample, num_cameras=6, image_hw=(224, 480), grid_shape=(400, 200), num_tasks=2)
    assert sample["token"] == KEYFRAME
    # Real photographs, ImageNet-normalised: every camera has texture, not a constant.
    assert all(float(sample["images"][c].std()) > 0.3 for c in range(6))


def test_samples_without_camera_data_are_skipped_with_a_count(prepared):
    _, report = prepared
    # 404 mini samples, sample_data only for the first keyframe of scene-0061.
    assert (report.samples, report.skipped) == (1, 403)


def test_intrinsics_are_the_calibrated_ones_scaled_by_0_3_and_cropped_by_46_rows(prepared):
    dm, _ = prepared
    sample = dm.dataset("train")[0]
    sample_data = json.loads((FIXTURE / "v1.0-mini" / "sample_data.json").read_text())
    for c, channel in enumerate(NUSCENES_CAMERAS):
        k = np.array(calibrated(channel, sample_data)["camera_intrinsic"])
        got = sample["intrinsics"][c].double().numpy()
        # Pixel-centre convention of lara.geometry.adjust_intrinsics: c' = s (c + 0.5) - 0.5.
        expected = np.array(
            [
                [0.3 * k[0, 0], 0.0, 0.3 * (k[0, 2] + 0.5) - 0.5],
                [0.0, 0.3 * k[1, 1], 0.3 * (k[1, 2] + 0.5) - 0.5 - 46],
                [0.0, 0.0, 1.0],
            ]
        )
        np.testing.assert_allclose(got, expected, atol=1e-3, err_msg=channel)


def quaternion_rotate(q, v):
    """Rotate v by unit quaternion q = (w, x, y, z) with the Hamilton product q v q* (independent of geometry.py)."""
    w, x, y, z = q / np.linalg.norm(q)
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_cam_to_ego_is_built_from_the_real_quaternions(prepared):
    dm, _ = prepared
    sample = dm.dataset("train")[0]
    sample_data = json.loads((FIXTURE / "v1.0-mini" / "sample_data.json").read_text())
    # Optical-axis headings of the rig in REFERENCE.md (degrees, left positive), within 3 degrees.
    headings = {"CAM_FRONT_LEFT": 55.2, "CAM_FRONT": 0.3, "CAM_FRONT_RIGHT": -56.4,
                "CAM_BACK_LEFT": 108.6, "CAM_BACK": 179.9, "CAM_BACK_RIGHT": -110.8}
    for c, channel in enumerate(NUSCENES_CAMERAS):
        calib = calibrated(channel, sample_data)
        m = sample["cam_to_ego"][c].double().numpy()
        q = np.array(calib["rotation"])
        for axis in range(3):
            np.testing.assert_allclose(m[:3, axis], quaternion_rotate(q, np.eye(3)[axis]), atol=1e-6)
        np.testing.assert_allclose(m[:3, 3], calib["translation"], atol=1e-6)
        np.testing.assert_allclose(m[3], [0, 0, 0, 1])
        z = m[:3, 2]  # camera optical axis in the ego frame
        heading = math.degrees(math.atan2(z[1], z[0]))
        assert abs((heading - headings[channel] + 180) % 360 - 180) < 3.0, (channel, heading)


def test_neighbouring_cameras_rays_agree_where_their_views_overlap(prepared):
    """A far point seen by camera A is seen by its neighbour B along a ray of B's feature map,
    and the overlap is a few degrees of azimuth wide (REFERENCE.md: 5-11 degrees on one rig)."""
    dm, _ = prepared
    batch = torch.utils.data.default_collate([dm.dataset("train")[0]])
    k, e = batch["intrinsics"].double(), batch["cam_to_ego"].double()
    ring = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT"]
    idx = {c: NUSCENES_CAMERAS.index(c) for c in ring}

    def overlap(a, b, stride):
        """Rays of A (ego frame) whose point 200 m away lands inside B's image, and B's rays."""
        dirs = ray_directions(k, e, 224 // stride, 480 // stride, stride)[0].numpy().reshape(6, -1, 3)
        far = e[0, a, :3, 3].numpy() + 200.0 * dirs[a]
        uv, depth = project_points(far, k[0, b].numpy(), e[0, b].numpy())
        seen = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < 480) & (uv[:, 1] >= 0) & (uv[:, 1] < 224)
        to_far = far[seen] - e[0, b, :3, 3].numpy()
        return dirs[a][seen], to_far / np.linalg.norm(to_far, axis=1, keepdims=True), dirs[b]

    for a_name, b_name in zip(ring, ring[1:] + ring[:1]):
        a, b = idx[a_name], idx[b_name]
        rays_a, _, _ = overlap(a, b, stride=2)
        assert len(rays_a) > 0, f"{a_name} and {b_name} must overlap"
        azimuth = np.degrees(np.arctan2(rays_a[:, 1], rays_a[:, 0]))
        azimuth = (azimuth - azimuth[0] + 180) % 360 - 180  # unwrap around the first ray
        width = azimuth.max() - azimuth.min()
        # This car's calibration measures 4.3 (back / back-left) to 12.2 degrees (back-left /
        # front-left); a transposed rotation or a mis-ordered rig gives none or far more.
        assert 3.0 < width < 14.0, (a_name, b_name, width)
        # On the model's stride-8 feature map, every overlapping ray of A has a ray of B within
        # one feature cell (8 px / fx radians).
        _, to_far, rays_b = overlap(a, b, stride=8)
        cell_angle = 8.0 / float(k[0, b, 0, 0])
        nearest = np.arccos(np.clip(to_far @ rays_b.T, -1, 1)).min(axis=1)
        assert nearest.max() < cell_angle, (a_name, b_name, math.degrees(nearest.max()))


def test_no_annotations_give_an_empty_vehicle_target_and_visibility_map(prepared):
    dm, _ = prepared
    sample = dm.dataset("train")[0]
    assert float(sample["bev"][0].sum()) == 0.0
    assert bool((sample["visibility"] == NO_VEHICLE).all())


def test_drivable_area_from_the_v1_map_mask_matches_the_devkit(prepared):
    dm, _ = prepared
    drivable = dm.dataset("train")[0]["bev"][1].numpy()
    # The ego car stands on the road: the 4 cells around the origin are drivable.
    assert drivable[199:201, 99:101].all()
    # nuscenes-devkit 1.2.0, MapMask.is_on_mask at the same 400 x 200 cell centres (measured once
    # in a throwaway venv): 30,712 drivable cells. One cell centre sits on a pixel boundary.
    assert abs(int(drivable.sum()) - 30712) <= 2
    # Singapore drives on the left: the carriageway extends to the ego's right (y < 0), and the
    # left camera sees a pavement, so 5 m to the left is not road but 5 m to the right is.
    assert drivable[200, 100 - 20] == 1 and drivable[200, 100 + 20] == 0


def test_a_subset_of_cameras_comes_out_in_the_order_asked(prepared):
    dm, _ = prepared
    two = NuScenesDataModule(dataroot=dm.dataroot, version="v1.0-mini", grid=SETTING1, tasks=["vehicle"],
                             cameras=["CAM_BACK", "CAM_FRONT"], batch_size=1)
    sample, full = two.dataset("train")[0], dm.dataset("train")[0]
    check_sample(sample, num_cameras=2, image_hw=(224, 480), grid_shape=(400, 200), num_tasks=1)
    for c, channel in enumerate(["CAM_BACK", "CAM_FRONT"]):
        k = NUSCENES_CAMERAS.index(channel)
        assert torch.equal(sample["images"][c], full["images"][k])
        assert torch.equal(sample["intrinsics"][c], full["intrinsics"][k])
        assert torch.equal(sample["cam_to_ego"][c], full["cam_to_ego"][k])


def test_training_reads_only_the_cache_and_the_images(tmp_path):
    root = make_dataroot(tmp_path / "nuscenes")
    grid = BevGrid(-10.0, 10.0, -10.0, 10.0, 0.5)
    NuScenesDataModule(dataroot=root, version="v1.0-mini", grid=grid).prepare_cache(progress=False)
    shutil.rmtree(root / "v1.0-mini")  # no table left to load
    dm = NuScenesDataModule(dataroot=root, version="v1.0-mini", grid=grid, batch_size=1)
    dm.prepare_data()  # a finished cache: nothing to do
    assert dm.dataset("train")[0]["token"] == KEYFRAME


def test_split_names_select_scenes(prepared):
    dm, _ = prepared
    assert dm.split_scenes["train"][0] == "scene-0061" and len(dm.split_scenes["train"]) == 8
    assert dm.split_scenes["test"] == dm.split_scenes["val"] == ("scene-0103", "scene-0916")
    # The val scenes have no sample_data in the fixture: a clear error, not an empty loader.
    with pytest.raises(ValueError, match="split 'val' has no keyframes"):
        dm.make_dataset("val")
