"""Lift-Splat: the lift / splat geometry against hand computations, and the model's interface."""

import math

import numpy as np
import pytest
import torch

from helpers import conv_layouts
from lara.data.simscenes.rig import rig_cameras, rig_specs
from lara.geometry import BevGrid, camera_rotation, project_points, rigid_transform, rotation_z
from lara.model.image_encoder import ImageEncoder
from lara.model.lift_splat import LiftSplat, depth_values, frustum_points, lift, splat

TINY_ENCODER = "mobilenetv3_small_050"  # the smallest timm backbone with stride-16 and stride-32 maps
SETTING1_LIKE = BevGrid(-50, 50, -25, 25, 5.0)  # 20 x 10: x 100 m by y 50 m, non-square
SQUARE = BevGrid(-50, 50, -50, 50, 4.0)  # 25 x 25


def one_camera(yaw=30.0, pitch=5.0, roll=-2.0, translation=(1.2, -0.4, 1.6)):
    """K [1, 1, 3, 3] and cam_to_ego [1, 1, 4, 4] of a yawed, pitched and rolled camera (float64)."""
    k = np.array([[90.0, 0.0, 41.3], [0.0, 95.0, 23.7], [0.0, 0.0, 1.0]])
    pose = rigid_transform(camera_rotation(yaw, pitch, roll), translation)
    return torch.tensor(k)[None, None], torch.tensor(pose)[None, None]


def nuscenes_batch(b=2, hw=(32, 64), seed=0):
    """Random images and the nuScenes rig of SimScenes (6 cameras) at hw."""
    k, pose = rig_cameras(rig_specs("nuscenes"), hw)
    torch.manual_seed(seed)
    images = torch.randn(b, len(k), 3, *hw)
    expand = lambda a: torch.tensor(a, dtype=torch.float32).expand(b, *a.shape).clone()
    return images, expand(k), expand(pose)


def tiny_lift_splat(grid=SETTING1_LIKE, **kw):
    options = dict(
        encoder=ImageEncoder(name=TINY_ENCODER, out_channels=16, strides=(16, 32)),
        grid=grid,
        num_outputs=2,
        context_channels=8,
        bev_width=8,
        num_cameras=6,
        image_size=(32, 64),
    )
    options.update(kw)
    return LiftSplat(**options)


# ----------------------------------------------------------------------------- geometry


def test_the_default_depths_are_the_official_frustums_4_to_44_m():
    depths = depth_values()
    assert len(depths) == 41 and depths[0] == 4.0 and depths[-1] == 44.0
    torch.testing.assert_close(depths[1:] - depths[:-1], torch.ones(40))


def test_frustum_points_project_back_to_their_pixel_at_their_depth():
    k, pose = one_camera()
    depths = depth_values((2.0, 30.0, 3.5))
    stride, offset = 16, 7.5
    pts = frustum_points(k, pose, (3, 5), stride, offset, depths)  # [1, 1, D, 3, 5, 3]
    assert pts.shape == (1, 1, len(depths), 3, 5, 3)
    uv, z = project_points(pts.reshape(-1, 3).numpy(), k[0, 0].numpy(), pose[0, 0].numpy())
    rows, cols = np.meshgrid(np.arange(3), np.arange(5), indexing="ij")
    expected_uv = np.stack([stride * cols + offset, stride * rows + offset], axis=-1)  # [3, 5, (u, v)]
    np.testing.assert_allclose(uv.reshape(len(depths), 3, 5, 2), np.broadcast_to(expected_uv, (len(depths), 3, 5, 2)), atol=1e-9)
    np.testing.assert_allclose(z.reshape(len(depths), 15), np.repeat(depths.numpy()[:, None], 15, axis=1), atol=1e-9)


def test_a_feature_at_one_pixel_and_one_depth_lands_in_the_cell_of_its_3d_point():
    grid = BevGrid(-20, 40, -10, 30, 0.5)  # 120 x 80, non-square
    k, pose = one_camera()
    depths = depth_values((4.0, 45.0, 1.0))
    stride, offset, (h, w) = 16, 7.5, (3, 5)
    # The pixel (16 * 4 + 7.5, 16 * 2 + 7.5), off the principal point, at depth 32 m: its range along the ray is
    # 34 m, so a range taken for the depth moves the point by 4 cells. Its cell centre is within 0.3 cells.
    row, col, bin_ = 2, 4, 28
    probs = torch.zeros(1, len(depths), h, w, dtype=torch.float64)
    probs[0, bin_, row, col] = 1.0  # a one-hot depth distribution at one cell, zero elsewhere
    context = torch.randn(1, 6, h, w, dtype=torch.float64)
    features = lift(probs, context)  # [1, D, h, w, 6]
    points = frustum_points(k, pose, (h, w), stride, offset, depths)
    bev = splat(points.reshape(1, -1, 3), features.reshape(1, -1, 6), grid, z_bounds=(-10.0, 10.0))
    assert bev.shape == (1, 6, *grid.shape)

    # By hand: the camera point d K^-1 [u, v, 1], moved into the ego frame, and the cell whose centre is nearest.
    u, v, d = stride * col + offset, stride * row + offset, float(depths[bin_])
    cam = d * np.linalg.inv(k[0, 0].numpy()) @ np.array([u, v, 1.0])
    ego = pose[0, 0].numpy()[:3, :3] @ cam + pose[0, 0].numpy()[:3, 3]
    i, j = np.floor(grid.metres_to_index(ego[:2]) + 0.5).astype(int)
    assert 0 <= i < grid.shape[0] and 0 <= j < grid.shape[1]
    torch.testing.assert_close(bev[0, :, i, j], context[0, :, row, col])
    bev[0, :, i, j] = 0.0
    assert bev.abs().max() == 0.0  # nothing anywhere else


def test_splat_conserves_the_features_it_keeps_and_drops_the_points_outside():
    grid = BevGrid(-10, 10, -6, 8, 1.0)  # 20 x 14
    z_bounds = (-2.0, 2.0)
    rng = np.random.default_rng(0)
    b, p, c = 2, 600, 3
    pts = rng.uniform([-13, -9, -4], [13, 11, 4], size=(b, p, 3))
    pts[:, :40, 0] = rng.uniform(-10.9, -10.0, size=(b, 40))  # just below x_min: truncation towards zero would keep them
    pts[:, 40:80, 1] = rng.uniform(-6.9, -6.0, size=(b, 40))  # just below y_min
    pts[:, 80:100, 2] = rng.uniform(-2.9, -2.0, size=(b, 20))  # just below z_min
    feats = rng.normal(size=(b, p, c))
    bev = splat(torch.tensor(pts), torch.tensor(feats), grid, z_bounds).numpy()  # [B, c, X, Y]

    inside = (
        (pts[..., 0] >= grid.x_min) & (pts[..., 0] < grid.x_max)
        & (pts[..., 1] >= grid.y_min) & (pts[..., 1] < grid.y_max)
        & (pts[..., 2] >= z_bounds[0]) & (pts[..., 2] < z_bounds[1])
    )
    assert 0.2 < inside.mean() < 0.8 and not inside[:, :100].any()
    # Conservation, per sample and channel: everything in = what the grid holds + what fell outside.
    np.testing.assert_allclose(bev.sum(axis=(2, 3)), (feats * inside[..., None]).sum(axis=1), atol=1e-9)
    np.testing.assert_allclose(feats.sum(axis=1), bev.sum(axis=(2, 3)) + (feats * ~inside[..., None]).sum(axis=1), atol=1e-9)
    # And each cell holds the sum of its own points (histogram by hand, cell = floor of the metric offset).
    expected = np.zeros((b, *grid.shape, c))
    for s in range(b):
        keep = inside[s]
        i = np.floor((pts[s, keep, 0] - grid.x_min) / grid.resolution).astype(int)
        j = np.floor((pts[s, keep, 1] - grid.y_min) / grid.resolution).astype(int)
        np.add.at(expected[s], (i, j), feats[s, keep])
    np.testing.assert_allclose(bev, expected.transpose(0, 3, 1, 2), atol=1e-9)


def test_rotating_the_rig_90_degrees_about_ego_z_rotates_the_splatted_cells():
    grid = BevGrid(-20, 20, -20, 20, 1.0)  # square and centred: a quarter turn maps cells onto cells
    n = grid.shape[0]
    k, pose = one_camera(yaw=20.0)
    turn = torch.tensor(rigid_transform(rotation_z(math.pi / 2), (0.0, 0.0, 0.0)))
    depths = depth_values((4.0, 25.0, 1.0))
    h, w, c = 3, 5, 4
    torch.manual_seed(0)
    features = torch.randn(1, len(depths) * h * w, c, dtype=torch.float64)
    bevs = []
    for cam_to_ego in (pose, turn @ pose):
        points = frustum_points(k, cam_to_ego, (h, w), 16, 0.0, depths)
        bevs.append(splat(points.reshape(1, -1, 3), features, grid, (-10.0, 10.0)))
    before, after = bevs
    # (x, y) -> (-y, x): cell (i, j) with centre (x_min + i + 0.5, y_min + j + 0.5) goes to (n - 1 - j, i).
    occupied = (before[0].abs().sum(0) > 0).nonzero().tolist()
    assert len(occupied) > 20
    for i, j in occupied:
        torch.testing.assert_close(after[0, :, n - 1 - j, i], before[0, :, i, j])
    assert after.abs().sum().item() == pytest.approx(before.abs().sum().item())  # nothing else moved in

    # One point by hand: the first depth of cell (1, 2) (pixel (32, 16) at 4 m).
    cam = 4.0 * np.linalg.inv(k[0, 0].numpy()) @ np.array([32.0, 16.0, 1.0])
    x, y = (pose[0, 0].numpy()[:3, :3] @ cam + pose[0, 0].numpy()[:3, 3])[:2]
    i, j = np.floor(grid.metres_to_index(np.array([x, y])) + 0.5).astype(int)
    i_rot, j_rot = np.floor(grid.metres_to_index(np.array([-y, x])) + 0.5).astype(int)
    assert (i_rot, j_rot) == (n - 1 - j, i)
    one = torch.zeros(1, len(depths), h, w, dtype=torch.float64)
    one[0, 0, 1, 2] = 1.0
    context = torch.ones(1, 1, h, w, dtype=torch.float64)
    points = frustum_points(k, turn @ pose, (h, w), 16, 0.0, depths)
    single = splat(points.reshape(1, -1, 3), lift(one, context).reshape(1, -1, 1), grid, (-10.0, 10.0))
    assert single[0, 0, i_rot, j_rot] == 1.0 and single.sum() == 1.0


# ----------------------------------------------------------------------------- model


@pytest.mark.parametrize("grid", [SETTING1_LIKE, SQUARE], ids=["setting1_like_20x10", "square_25x25"])
def test_forward_gives_t_logits_on_the_grid(grid):
    model = tiny_lift_splat(grid=grid)
    logits = model(*nuscenes_batch())
    assert logits.shape == (2, 2, *grid.shape)
    assert torch.isfinite(logits).all()


def test_the_encoder_runs_nhwc_and_the_bev_cnn_keeps_its_own_layout():
    model = tiny_lift_splat(bev_width=64)  # the paper's width: NCHW on the CPU (lara.model.bev_cnn)
    assert conv_layouts(model.encoder) == {"nhwc"} and conv_layouts(model.bev_cnn) == {"nchw"}
    assert conv_layouts(tiny_lift_splat().bev_cnn) == {"nhwc"}
    assert model(*nuscenes_batch()).shape == (2, 2, *SETTING1_LIKE.shape)


def test_the_splatted_map_is_not_empty_for_the_nuscenes_rig():
    # The default depths (4..44 m) and z bounds put most of the frustum inside a 100 m x 50 m grid.
    _, k, pose = nuscenes_batch(b=1)
    model = tiny_lift_splat()
    points = frustum_points(k, pose, (2, 4), 16, 0.0, model.depths)
    bev = splat(points.reshape(1, -1, 3), torch.ones(1, points[0].numel() // 3, 1), model.grid, model.z_bounds)
    assert bev.sum() > 0.5 * points[0].numel() / 3 and (bev > 0).sum() > 30


def test_forward_splats_each_cell_at_its_pixel_and_the_depth_the_depthnet_picks():
    # A depthnet that puts every cell at depth 10 m (bin 6) with context 1: the BEV map the CNN reads counts, per
    # cell, the feature cells whose pixel (16 u + pixel_offset) at 10 m falls there, computed by hand below.
    grid = BevGrid(-20, 20, -20, 20, 1.0)
    encoder = ImageEncoder(name=TINY_ENCODER, out_channels=16, strides=(16, 32), pixel_offset=5.0)
    model = tiny_lift_splat(grid=grid, encoder=encoder).eval()
    with torch.no_grad():
        model.depthnet.weight.zero_()
        model.depthnet.bias.zero_()
        model.depthnet.bias[6] = 100.0  # depth logits come first (depths 4, 5, ..., so bin 6 is 10 m)
        model.depthnet.bias[len(model.depths):] = 1.0  # then the context
    seen = []
    model.bev_cnn.register_forward_hook(lambda module, args, out: seen.append(args[0]))
    images, k, pose = nuscenes_batch(b=1)
    with torch.no_grad():
        model(images, k, pose)
    expected = np.zeros(grid.shape)
    for cam in range(6):
        kinv, p = np.linalg.inv(k[0, cam].double().numpy()), pose[0, cam].double().numpy()
        for row in range(2):  # 32 x 64 images at stride 16: 2 x 4 feature cells
            for col in range(4):
                ego = p[:3, :3] @ (10.0 * kinv @ np.array([16 * col + 5.0, 16 * row + 5.0, 1.0])) + p[:3, 3]
                i, j = np.floor(grid.metres_to_index(ego[:2]) + 0.5).astype(int)
                expected[i, j] += 1.0
    bev = seen[0][0].numpy()  # [Cc, X, Y]
    assert expected.sum() == 48 and bev.shape == (8, *grid.shape)
    np.testing.assert_allclose(bev, np.broadcast_to(expected, bev.shape), atol=1e-5)


def test_gradients_reach_every_parameter():
    torch.manual_seed(0)
    model = tiny_lift_splat()
    # The BEV CNN zero-inits each residual block's last BN (as LSS's resnet18(zero_init_residual=True)), which
    # leaves the conv before it without gradient at step 0: give those BNs a weight first.
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            torch.nn.init.uniform_(m.weight, 0.5, 1.5)
    model(*nuscenes_batch()).square().mean().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().max() > 0, name


def test_permuting_the_cameras_with_their_calibrations_gives_the_same_output():
    model = tiny_lift_splat().eval()
    images, k, pose = nuscenes_batch()
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    with torch.no_grad():
        plain = model(images, k, pose)
        permuted = model(images[:, perm], k[:, perm], pose[:, perm])
        shuffled = model(images[:, perm], k, pose)  # images without their calibrations: a different map
    torch.testing.assert_close(permuted, plain, atol=1e-5, rtol=1e-5)
    assert (shuffled - plain).abs().max() > 1e-4


def test_paper_scale_parameter_count_matches_the_official_model():
    # The official LiftSplatShoot (src/models.py, grid 200 x 200, final_dim 128 x 352, D 41, camC 64, outC 1) has
    # 14,291,918 trainable parameters, 1,693,160 of them in EfficientNet-B0's head (_conv_head, _bn1, _fc), which its
    # forward never uses: 12,598,758 without them.
    model = LiftSplat(
        encoder=ImageEncoder("efficientnet_b0", strides=(16, 32), out_channels=512),
        grid=BevGrid(-50, 50, -50, 50, 0.5),
        num_outputs=1,
        image_size=(128, 352),
    )
    assert len(model.depths) == 41 and model.depthnet.out_channels == 41 + 64
    assert model.num_parameters() == 12_598_758


def test_accept_num_cameras_changes_the_camera_count_forward_accepts():
    model = tiny_lift_splat().eval()
    images, k, pose = nuscenes_batch(b=1)
    with pytest.raises(ValueError, match="num_cameras=6"):
        model(images[:, :5], k[:, :5], pose[:, :5])
    model.accept_num_cameras(5)
    assert model(images[:, :5], k[:, :5], pose[:, :5]).shape == (1, 2, *SETTING1_LIKE.shape)
    model.accept_num_cameras(None)
    assert model(images[:, :4], k[:, :4], pose[:, :4]).shape == (1, 2, *SETTING1_LIKE.shape)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(depth_bins=[4, 4, 1]), r"^depth_bins=\[4, 4, 1\]"),
        (dict(depth_bins=[4, 45, -1]), r"^depth_bins=\[4, 45, -1\]"),
        (dict(depth_bins=[0, 45, 1]), r"^depth_bins=\[0, 45, 1\]"),
        (dict(depth_bins=[4, 45]), r"^depth_bins=\[4, 45\]: must be \[start, stop, step\]"),
        (dict(z_bounds=[10, -10]), r"^z_bounds=\[10.0, -10.0\]"),
        (dict(z_bounds=[1, 2, 3]), r"^z_bounds="),
        (dict(context_channels=0), r"^context_channels=0"),
        (dict(bev_width=0), r"^bev_width=0"),
        (dict(num_outputs=0), r"^num_outputs"),
        (dict(encoder=ImageEncoder(name=TINY_ENCODER, strides=(16, 32), fuse=False)), r"^encoder.out_channels is None"),
    ],
)
def test_bad_arguments_are_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        tiny_lift_splat(**kw)


def test_wrong_input_shapes_name_the_tensor():
    model = tiny_lift_splat()
    images, k, pose = nuscenes_batch(b=1)
    with pytest.raises(ValueError, match=r"^images must be \[B, C, 3, H, W\]"):
        model(images[0], k, pose)
    with pytest.raises(ValueError, match=r"image_size=\[32, 64\]"):
        model(torch.randn(1, 6, 3, 32, 48), k, pose)
    with pytest.raises(ValueError, match=r"^intrinsics must be \[1, 6, 3, 3\]"):
        model(images, k[..., :2], pose)
    with pytest.raises(ValueError, match=r"^cam_to_ego must be \[1, 6, 4, 4\]"):
        model(images, k, pose[:, :, :3])
