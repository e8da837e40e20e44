"""Facts about the camera geometry the ray embeddings are built on (lara.geometry)."""

import math

import numpy as np
import pytest
import torch

from lara.embeddings.input import PluckerEmbedding
from lara.geometry import (
    ResizeCrop,
    adjust_intrinsics,
    camera_origins,
    camera_rotation,
    feature_pixel_centres,
    project_points,
    ray_directions,
    resize_crop_for,
    rigid_transform,
)

# REFERENCE.md rig: name -> (t, yaw, pitch, roll, fx, cx, cy), sensor -> ego, metres / degrees.
RIG = {
    "CAM_FRONT": ((1.701, 0.016, 1.511), 0.3, -0.3, 0.1, 1266.4, 816.3, 491.5),
    "CAM_FRONT_LEFT": ((1.524, 0.495, 1.509), 55.2, 0.1, -0.1, 1272.6, 826.6, 479.8),
    "CAM_FRONT_RIGHT": ((1.551, -0.493, 1.496), -56.4, -0.8, -0.5, 1260.8, 808.0, 495.3),
    "CAM_BACK_LEFT": ((1.036, 0.485, 1.591), 108.6, -0.9, 0.2, 1256.7, 792.1, 492.8),
    "CAM_BACK_RIGHT": ((1.015, -0.481, 1.562), -110.8, -0.9, -0.6, 1259.5, 807.3, 501.2),
    "CAM_BACK": ((0.028, 0.003, 1.579), 179.9, 1.0, -0.2, 809.2, 829.2, 481.8),
}


def intrinsics(fx, cx, cy) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]])


def as_batch(k: np.ndarray, cam_to_ego: np.ndarray):
    """One camera as [1, 1, 3, 3], [1, 1, 4, 4] float64 tensors."""
    return torch.tensor(k)[None, None], torch.tensor(cam_to_ego)[None, None]


@pytest.mark.parametrize("name", list(RIG))
def test_principal_ray_points_along_the_camera_yaw(name):
    t, yaw, pitch, roll, fx, cx, cy = RIG[name]
    # Put the principal point on the pixel feature cell (row 14, column 30) sees at stride 8.
    k = intrinsics(fx * 0.3, 8 * 30, 8 * 14)
    cam_to_ego = rigid_transform(camera_rotation(yaw, pitch, roll), t)
    dirs = ray_directions(*as_batch(k, cam_to_ego), 28, 60, 8)[0, 0]  # [h, w, 3]
    principal = dirs[14, 30].numpy()
    azimuth = math.degrees(math.atan2(principal[1], principal[0]))
    elevation = math.degrees(math.asin(principal[2]))
    assert azimuth == pytest.approx(yaw, abs=1e-6)
    assert elevation == pytest.approx(-pitch, abs=1e-6)  # positive pitch looks down


def test_cam_front_principal_ray_is_ego_forward():
    t, yaw, pitch, roll, fx, cx, cy = RIG["CAM_FRONT"]
    k = intrinsics(fx, 8 * 100, 8 * 60)
    cam_to_ego = rigid_transform(camera_rotation(yaw, pitch, roll), t)
    principal = ray_directions(*as_batch(k, cam_to_ego), 112, 200, 8)[0, 0, 60, 100].numpy()
    # Within half a degree of +x: the rig's 0.3 deg yaw and pitch.
    assert math.degrees(math.acos(principal[0])) < 0.5
    # Image right is ego right (-y), image down is ego down (-z).
    right = ray_directions(*as_batch(k, cam_to_ego), 112, 200, 8)[0, 0, 60, 199].numpy()
    below = ray_directions(*as_batch(k, cam_to_ego), 112, 200, 8)[0, 0, 111, 100].numpy()
    assert right[1] < -0.3 and below[2] < -0.2


def test_feature_cell_pixels_are_stride_times_index_plus_the_encoder_offset():
    # Offset 0 is the measured receptive-field centre of the shipped encoders (test_paper_fidelity.py).
    centres = feature_pixel_centres(2, 3, 8)  # [h, w, (u, v)]
    assert centres[0, 0].tolist() == [0.0, 0.0]
    assert centres[1, 2].tolist() == [8 * 2, 8 * 1]
    assert feature_pixel_centres(2, 3, 8, 3.5)[1, 2].tolist() == [8 * 2 + 3.5, 8 * 1 + 3.5]  # the older tables
    # Stride 1 is the identity on pixel centres.
    assert feature_pixel_centres(2, 2, 1)[1, 1].tolist() == [1.0, 1.0]


@pytest.mark.parametrize("offset", [0.0, 3.5])
def test_ray_of_a_feature_cell_goes_through_the_pixel_it_sees(offset):
    k = intrinsics(100.0, 40.0, 30.0)
    cam_to_ego = rigid_transform(camera_rotation(0.0), (0.0, 0.0, 0.0))
    d = ray_directions(*as_batch(k, cam_to_ego), 4, 5, 8, offset)[0, 0, 1, 2].numpy()
    # Cell (row 1, column 2) sees pixel (16, 8) + offset, its receptive-field centre.
    uv, depth = project_points(d[None] * 10.0, k, cam_to_ego)
    assert depth[0] > 0
    np.testing.assert_allclose(uv[0], [16 + offset, 8 + offset], atol=1e-9)


@pytest.mark.parametrize("big_offset", [0.0, 7.5])
def test_rays_are_unchanged_when_the_image_is_resized_with_its_intrinsics(big_offset):
    t, yaw, pitch, roll, fx, cx, cy = RIG["CAM_FRONT_LEFT"]
    k_big = intrinsics(fx, cx, cy)
    cam_to_ego = rigid_transform(camera_rotation(yaw, pitch, roll), t)
    # Halve a 1600 x 896 image: pixel p of the big image is pixel 0.5 (p + 0.5) - 0.5 of the
    # 800 x 448 one, so stride-16 cell u seeing 16 u + o is stride-8 cell u seeing 8 u + (o - 0.5) / 2.
    half = ResizeCrop(scale_x=0.5, scale_y=0.5, resized_hw=(448, 800), crop_top=0, crop_left=0, out_hw=(448, 800))
    k_small = adjust_intrinsics(k_big, half)
    rays_big = ray_directions(*as_batch(k_big, cam_to_ego), 56, 100, 16, big_offset)
    rays_small = ray_directions(*as_batch(k_small, cam_to_ego), 56, 100, 8, (big_offset - 0.5) / 2)
    torch.testing.assert_close(rays_small, rays_big, atol=1e-12, rtol=0)


def test_nuscenes_resize_crop_moves_projections_like_the_pixels():
    t, yaw, pitch, roll, fx, cx, cy = RIG["CAM_FRONT"]
    k = intrinsics(fx, cx, cy)
    cam_to_ego = rigid_transform(camera_rotation(yaw, pitch, roll), t)
    op = resize_crop_for((900, 1600), (224, 480))
    assert (op.scale_x, op.crop_top) == (0.3, 46)
    points = np.array([[10.0, 2.0, 0.5], [30.0, -5.0, 1.0], [6.0, 0.5, -1.0]])
    uv, _ = project_points(points, k, cam_to_ego)
    uv_new, _ = project_points(points, adjust_intrinsics(k, op), cam_to_ego)
    # A pixel centre u of the source lands on s (u + 0.5) - 0.5 of the resized image, minus the crop.
    expected = np.stack([0.3 * (uv[:, 0] + 0.5) - 0.5, op.scale_y * (uv[:, 1] + 0.5) - 0.5 - 46], axis=-1)
    np.testing.assert_allclose(uv_new, expected, atol=1e-9)


def test_plucker_moment_is_taken_per_ray_with_batch_size_3():
    # B = 3 and C = 3: a cross product over the first axis of size 3 (the official
    # torch.cross without dim) would mix the batch items.
    rng = np.random.default_rng(0)
    ks, poses = [], []
    for b in range(3):
        for c in range(3):
            ks.append(intrinsics(50.0 + 10 * c, 20.0, 12.0))
            poses.append(rigid_transform(camera_rotation(rng.uniform(-180, 180)), rng.normal(size=3) * 2))
    k = torch.tensor(np.array(ks)).view(3, 3, 3, 3)
    cam_to_ego = torch.tensor(np.array(poses)).view(3, 3, 4, 4)
    raw = PluckerEmbedding(num_cameras=3)(k, cam_to_ego, feat_hw=(3, 5), stride=8)  # [3, 3, 3, 5, 9]
    assert raw.shape == (3, 3, 3, 5, 9)
    o, d, m = raw[..., :3].numpy(), raw[..., 3:6].numpy(), raw[..., 6:].numpy()
    np.testing.assert_allclose(o[:, :, 0, 0], camera_origins(cam_to_ego).numpy())
    np.testing.assert_allclose(m, np.cross(o, d, axis=-1), atol=1e-12)
    # The moment is a property of the line: sliding the origin along the ray leaves it unchanged.
    np.testing.assert_allclose(np.cross(o + 7.0 * d, d, axis=-1), m, atol=1e-9)
