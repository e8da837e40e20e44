"""Simple-BEV: voxel centres, their projection and sampling, the camera average, and the model's interface."""

import numpy as np
import pytest
import torch
from torch import nn

from lara.data.simscenes.rig import rig_cameras, rig_specs
from lara.geometry import BevGrid, camera_rotation, project_points, rigid_transform
from lara.model.image_encoder import ImageEncoder
from lara.model.simple_bev import (
    MIN_DEPTH,
    SimpleBEV,
    in_image,
    lift_to_voxels,
    project_to_cameras,
    sample_features,
    visible_points,
    voxel_centres,
)

TINY_ENCODER = "mobilenetv3_small_050"
SETTING1_LIKE = BevGrid(-50, 50, -25, 25, 2.0)  # 50 x 25: non-square, odd
SQUARE = BevGrid(-50, 50, -50, 50, 4.0)  # 25 x 25


def nuscenes_rig(image_hw, batch=1):
    """The nuScenes-like rig of SimScenes for H x W images: intrinsics [B, 6, 3, 3], cam_to_ego [B, 6, 4, 4]."""
    k, pose = rig_cameras(rig_specs("nuscenes"), image_hw)
    k, pose = torch.tensor(k, dtype=torch.float32), torch.tensor(pose, dtype=torch.float32)
    return k.expand(batch, -1, -1, -1).clone(), pose.expand(batch, -1, -1, -1).clone()


def pinhole(h, w, focal):
    return torch.tensor([[focal, 0.0, (w - 1) / 2], [0.0, focal, (h - 1) / 2], [0.0, 0.0, 1.0]])


def pose(yaw_deg, position=(0.0, 0.0, 1.5)):
    return torch.tensor(rigid_transform(camera_rotation(yaw_deg), position), dtype=torch.float32)


def ramp_features(cameras, h, w):
    """[1, C, 2, h, w]: channel 0 = 1 + column, channel 1 = 1 + row (bilinear sampling reads a ramp exactly)."""
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    return torch.stack([1.0 + u, 1.0 + v]).expand(1, cameras, 2, h, w).clone()


def tiny_simple_bev(grid=SETTING1_LIKE, cameras=6, image_size=(32, 64), **kw):
    options = dict(
        encoder=ImageEncoder(name=TINY_ENCODER, out_channels=16),
        grid=grid,
        num_outputs=2,
        num_cameras=cameras,
        image_size=image_size,
        z_bounds=(-2.0, 4.0),
        z_cells=3,
        feature_channels=8,
        bev_channels=8,
        decoder_width=8,
    )
    options.update(kw)
    return SimpleBEV(**options)


def batch(b=2, image_hw=(32, 64), seed=0):
    torch.manual_seed(seed)
    return (torch.randn(b, 6, 3, *image_hw), *nuscenes_rig(image_hw, b))


# ----------------------------------------------------------------------------- geometry


def test_voxel_centres_are_the_bev_cell_centres_at_each_height_cell():
    grid = BevGrid(-10, 10, -4, 6, 2.0)  # 10 x 5
    centres = voxel_centres(grid, z_bounds=(-1.0, 3.0), z_cells=4)
    assert centres.shape == (10, 5, 4, 3)
    # voxel (i, j, k): (x_min + (i + 0.5) res, y_min + (j + 0.5) res, z_min + (k + 0.5) dz), dz = 1 m
    torch.testing.assert_close(centres[3, 1, 2], torch.tensor([-10 + 3.5 * 2, -4 + 1.5 * 2, -1 + 2.5 * 1.0]))
    np.testing.assert_allclose(centres[:, :, 0, :2].numpy(), grid.cell_centres(), atol=1e-6)


def test_a_voxel_centre_projects_to_the_pixel_the_calibration_gives_and_reads_the_feature_there():
    h, w, stride, offset = 56, 120, 8, 3.5
    intrinsics, cam_to_ego = nuscenes_rig((h, w))
    centres = voxel_centres(BevGrid(-30, 30, -20, 20, 4.0), z_bounds=(-1.0, 3.0), z_cells=2)
    points = centres.reshape(-1, 3).numpy().astype(np.float64)

    uv, depth = project_to_cameras(centres.reshape(-1, 3), intrinsics, cam_to_ego)  # [1, 6, P, 2], [1, 6, P]
    fh, fw = h // stride, w // stride
    features = ramp_features(1, fh, fw)
    edge_band = 0  # voxels in the image but beyond the outermost cell centres
    for cam in range(6):
        hand_uv, hand_depth = project_points(points, intrinsics[0, cam].double().numpy(), cam_to_ego[0, cam].double().numpy())
        np.testing.assert_allclose(depth[0, cam].numpy(), hand_depth, rtol=1e-5, atol=1e-4)
        front = hand_depth > 0.5
        assert front.sum() > 20
        np.testing.assert_allclose(uv[0, cam][front].numpy(), hand_uv[front], rtol=1e-5, atol=1e-2)

        # One camera at a time: a voxel reads the feature cell (p - offset) / stride of its pixel p,
        # and nothing (0; the ramp is >= 1) where the hand projection leaves the image.
        lifted = lift_to_voxels(features, intrinsics[:, cam : cam + 1], cam_to_ego[:, cam : cam + 1], centres, (h, w), stride, offset)
        lifted = lifted.reshape(2, -1).numpy()  # [2, P]
        seen = (hand_depth > MIN_DEPTH) & np.all((hand_uv > -0.5) & (hand_uv < np.array([w, h]) - 0.5), axis=-1)
        cells = (hand_uv - offset) / stride
        inside = seen & np.all((cells >= 0) & (cells <= np.array([fw, fh]) - 1), axis=-1)  # between the cell centres
        assert inside.sum() > 10
        edge_band += (seen & ~inside).sum()
        np.testing.assert_allclose(lifted[:, inside].T, 1.0 + cells[inside], atol=2e-3)
        assert np.all(lifted[:, ~seen] == 0.0)
        assert np.all(lifted[:, seen] >= 1.0)  # off the cell centres but in the image: the edge cells
    assert edge_band > 0


def test_a_voxel_behind_a_camera_or_outside_its_image_gets_no_sample_from_it():
    h, w = 48, 64
    k = pinhole(h, w, focal=w / 2.0)  # 90 degree horizontal field of view
    intrinsics = torch.stack([k, k]).unsqueeze(0)  # [1, 2, 3, 3]
    # Camera 0 looks forward; camera 1, beside it, looks backward.
    cam_to_ego = torch.stack([pose(0.0), pose(180.0)]).unsqueeze(0)
    # ahead on camera 0's axis; 60 degrees to the left (outside both images); behind camera 0 on its axis
    points = torch.tensor([[10.0, 0.0, 1.5], [5.0, 8.66, 1.5], [-10.0, 0.0, 1.5]])
    uv, depth = project_to_cameras(points, intrinsics, cam_to_ego)
    valid = in_image(uv, depth, (h, w))
    assert valid[0].tolist() == [[True, False, False], [False, False, True]]
    # A point behind the camera is refused on its depth alone, wherever its pixel lands.
    centre = torch.tensor([[[[(w - 1) / 2, (h - 1) / 2]]]])
    assert not in_image(centre, torch.tensor([[[-5.0]]]), (h, w)).any()
    assert not in_image(centre, torch.tensor([[[0.0]]]), (h, w)).any()
    assert in_image(centre, torch.tensor([[[5.0]]]), (h, w)).all()

    # Camera 1's features, however large, reach neither the voxel ahead (behind camera 1) nor the
    # one to the left (outside both images: zero).
    torch.manual_seed(0)
    features = torch.randn(1, 2, 4, h // 8, w // 8)
    before = lift_to_voxels(features, intrinsics, cam_to_ego, points, (h, w), stride=8)  # [1, 4, 3]
    features[:, 1] = 1e6
    after = lift_to_voxels(features, intrinsics, cam_to_ego, points, (h, w), stride=8)
    torch.testing.assert_close(after[..., 0], before[..., 0])
    assert torch.all(after[..., 1] == 0.0)
    assert torch.all(after[..., 2] == 1e6)  # behind camera 0, seen by camera 1 alone


def test_a_voxel_seen_by_two_cameras_gets_the_mean_of_the_two_samples():
    h, w = 48, 64
    k = pinhole(h, w, focal=w / 2.0)  # +-45 degrees
    intrinsics = torch.stack([k, k]).unsqueeze(0)
    cam_to_ego = torch.stack([pose(0.0), pose(30.0)]).unsqueeze(0)  # camera 1 covers -15..75 degrees
    rad = np.radians([15.0, -35.0, 60.0, 180.0])  # both, camera 0 only, camera 1 only, neither
    points = torch.tensor(np.stack([20 * np.cos(rad), 20 * np.sin(rad), np.full(4, 1.5)], axis=-1), dtype=torch.float32)
    features = torch.stack([torch.full((3, h // 8, w // 8), 1.0), torch.full((3, h // 8, w // 8), 3.0)]).unsqueeze(0)
    lifted = lift_to_voxels(features, intrinsics, cam_to_ego, points, (h, w), stride=8)  # [1, 3, 4]
    torch.testing.assert_close(lifted[0], torch.tensor([2.0, 1.0, 3.0, 0.0]).expand(3, 4))

    # With varying features the mean is that of the two cameras' own samples.
    torch.manual_seed(0)
    features = torch.randn(1, 2, 3, h // 8, w // 8)
    uv, depth = project_to_cameras(points, intrinsics, cam_to_ego)
    samples = sample_features(features, uv, stride=8)  # [1, 2, 3, 4]
    lifted = lift_to_voxels(features, intrinsics, cam_to_ego, points, (h, w), stride=8)
    torch.testing.assert_close(lifted[0, :, 0], samples[0, :, :, 0].mean(0))
    torch.testing.assert_close(dense_camera_average(samples, in_image(uv, depth, (h, w))), lifted)


def dense_camera_average(samples, valid):
    """The reference: every point sampled in every camera, masked, averaged. samples [B, C, f, P]."""
    total = torch.where(valid.unsqueeze(2), samples, torch.zeros(())).sum(1)
    return total / valid.sum(1, keepdim=True).clamp(min=1)


def test_sampling_only_the_seen_voxels_gives_the_dense_lift_and_its_gradients():
    """lift_to_voxels samples each camera at the voxels it sees: the same values and feature
    gradients as sampling every voxel in every camera and masking (the plain way, 4x the work)."""
    torch.manual_seed(0)
    h, w = 48, 96
    k = pinhole(h, w, focal=w / 2.0)
    yaws = [55.0, 0.0, -55.0, 110.0, 180.0, -110.0]
    intrinsics = k.expand(2, 6, 3, 3).clone()
    cam_to_ego = torch.stack([pose(y) for y in yaws]).expand(2, 6, 4, 4).clone()
    cam_to_ego[1, :, :3, 3] += torch.tensor([0.5, -0.3, 0.2])  # the second sample's rig is moved
    centres = voxel_centres(BevGrid(-20.0, 20.0, -20.0, 20.0, 1.0), (-2.0, 4.0), 4)  # [40, 40, 4, 3]
    features = torch.randn(2, 6, 3, h // 8, w // 8, requires_grad=True)
    lifted = lift_to_voxels(features, intrinsics, cam_to_ego, centres, (h, w), stride=8, offset=3.5)
    uv, depth = project_to_cameras(centres.reshape(-1, 3), intrinsics, cam_to_ego)
    valid = in_image(uv, depth, (h, w))
    assert 0.1 < valid.float().mean() < 0.5  # the case at hand: each camera sees a part of the voxels
    dense = dense_camera_average(sample_features(features, uv, stride=8, offset=3.5), valid).reshape(lifted.shape)
    torch.testing.assert_close(lifted, dense, rtol=0, atol=1e-6)
    weights = torch.randn_like(dense)
    (grad_sparse,) = torch.autograd.grad((lifted * weights).sum(), features)
    (grad_dense,) = torch.autograd.grad((dense * weights).sum(), features)
    torch.testing.assert_close(grad_sparse, grad_dense, rtol=0, atol=1e-5)


def test_visible_points_lists_each_cameras_points_in_order_and_pads_them():
    valid = torch.tensor([[[True, False, True, True], [False, False, False, False], [False, True, False, False]]])
    index, keep = visible_points(valid)
    assert index.shape == keep.shape == (1, 3, 3)  # padded to the most points one camera sees
    assert index[0, 0].tolist() == [0, 2, 3] and keep[0, 0].all()
    assert not keep[0, 1].any()
    assert index[0, 2, 0] == 1 and keep[0, 2].tolist() == [True, False, False]


# ----------------------------------------------------------------------------- model


@pytest.mark.parametrize("grid", [SETTING1_LIKE, SQUARE], ids=["setting1_like", "square"])
def test_simple_bev_gives_t_logits_on_the_grid(grid):
    model = tiny_simple_bev(grid=grid)
    logits = model(*batch())
    assert logits.shape == (2, 2, *grid.shape)


def test_the_height_is_folded_into_channels_per_bev_cell():
    # The compressor sees channel f * Z + k of cell (i, j) = feature f of voxel (i, j, k).
    model = tiny_simple_bev().eval()
    images, intrinsics, cam_to_ego = batch()
    seen = {}
    model.compressor.register_forward_pre_hook(lambda module, args: seen.setdefault("bev", args[0]))
    with torch.no_grad():
        model(images, intrinsics, cam_to_ego)
        feats = model.feature_proj(model.encoder(images.flatten(0, 1)))
        voxels = lift_to_voxels(feats.unflatten(0, (2, 6)), intrinsics, cam_to_ego, model.voxels, (32, 64), 8)  # [B, f, X, Y, Z]
    bev = seen["bev"]  # [B, f*Z, X, Y]
    assert bev.shape == (2, 8 * 3, 50, 25)
    torch.testing.assert_close(bev[1, 5 * 3 + 2, 40, 3], voxels[1, 5, 40, 3, 2])
    torch.testing.assert_close(bev.unflatten(1, (8, 3)), voxels.permute(0, 1, 4, 2, 3))


def test_gradients_reach_every_parameter():
    model = tiny_simple_bev()
    # The residual blocks' last BN starts at zero (zero_init_residual), which blocks the gradient
    # to the block's other layers until the first step: start it at one here.
    for m in model.decoder.modules():
        if isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
    images, intrinsics, cam_to_ego = batch()
    model(images, intrinsics, cam_to_ego).square().mean().backward()
    names = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().gt(0).any()]
    assert not names


def test_permuting_the_cameras_with_their_calibrations_gives_the_same_output():
    model = tiny_simple_bev().eval()
    images, intrinsics, cam_to_ego = batch()
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    with torch.no_grad():
        out = model(images, intrinsics, cam_to_ego)
        permuted = model(images[:, perm], intrinsics[:, perm], cam_to_ego[:, perm])
    torch.testing.assert_close(permuted, out, atol=1e-5, rtol=1e-5)


def test_bad_arguments_and_inputs_are_refused_by_name():
    with pytest.raises(ValueError, match=r"^z_bounds=\[4.0, -2.0\]"):
        tiny_simple_bev(z_bounds=(4.0, -2.0))
    with pytest.raises(ValueError, match="^z_cells=0"):
        tiny_simple_bev(z_cells=0)
    with pytest.raises(ValueError, match="^feature_channels=0"):
        tiny_simple_bev(feature_channels=0)
    with pytest.raises(ValueError, match="^num_outputs=0"):
        tiny_simple_bev(num_outputs=0)
    with pytest.raises(ValueError, match="^encoder: .*fuse=True"):
        tiny_simple_bev(encoder=ImageEncoder(name=TINY_ENCODER, fuse=False))

    model = tiny_simple_bev()
    images, intrinsics, cam_to_ego = batch()
    with pytest.raises(ValueError, match="images has 5 cameras.*num_cameras=6"):
        model(images[:, :5], intrinsics[:, :5], cam_to_ego[:, :5])
    with pytest.raises(ValueError, match=r"images are 24 x 64 .*image_size=\[32, 64\]"):
        model(*batch(image_hw=(24, 64)))
    with pytest.raises(ValueError, match=r"cam_to_ego must be \[2, 6, 4, 4\]"):
        model(images, intrinsics, cam_to_ego[..., :3, :])
    model.accept_num_cameras(None)  # a camera removed at evaluation: the average takes any count
    assert model(images[:, :5], intrinsics[:, :5], cam_to_ego[:, :5]).shape == (2, 2, 50, 25)


def test_paper_scale_defaults():
    # The paper's lift: 8 height cells over 10 m (official code: train_nuscenes.py), latent_dim 128.
    model = SimpleBEV(encoder=ImageEncoder(name=TINY_ENCODER, out_channels=16), grid=BevGrid(-50, 50, -50, 50, 0.5), num_outputs=1)
    assert model.voxels.shape == (200, 200, 8, 3)
    assert (model.z_bounds, model.z_cells) == ((-4.5, 5.5), 8)
    assert model.compressor[0].in_channels == 128 * 8 and model.compressor[0].out_channels == 128
    assert [m.out_channels for m in (model.decoder.layer1[0].conv1, model.decoder.layer3[0].conv1)] == [64, 256]
