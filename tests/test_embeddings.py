"""Input and BEV-query embeddings: shapes, the paper's equations, and the official bugs fixed."""

import math

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from helpers import CONF, compose
from lara.config_checks import config_problems
from lara.embeddings.input import (
    CameraIndexEmbedding,
    CompositeEmbedding,
    InputEmbedding,
    FourierEmbedding,
    PetrEmbedding,
    RayEmbedding,
)
from lara.embeddings.query import CoordsRadialQuery, FourierQuery, LearnedQuery, QueryEmbedding
from lara.geometry import camera_rotation, rigid_transform
from lara.model_keys import option_targets
from lara.training.build import build_input_embedding



def rig(num_cameras: int, batch: int = 2, fx: float = 30.0, cx: float = 59.5, cy: float = 27.5):
    """A ring of cameras around the car: intrinsics [B, C, 3, 3], cam_to_ego [B, C, 4, 4]."""
    k = torch.tensor([[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]])
    poses = [
        torch.tensor(rigid_transform(camera_rotation(360.0 * c / num_cameras), (1.0, 0.1 * c, 1.5)), dtype=torch.float32)
        for c in range(num_cameras)
    ]
    return k.expand(batch, num_cameras, 3, 3).clone(), torch.stack(poses).expand(batch, -1, -1, -1).clone()


@pytest.mark.parametrize(
    "name, channels",
    [
        ("rays", 6),
        ("plucker", 9),
        ("cam_idx", 1),
        ("fourier", 102),
        ("petr", 48),
        ("rays_cam_idx_fourier", 6 + 1 + 102),
        ("cam_idx_fourier", 1 + 102),
    ],
)
def test_each_input_embedding_config_gives_its_shape(name, channels):
    emb = build_input_embedding(compose([f"input_emb={name}"]).input_emb, num_cameras=6)
    intrinsics, cam_to_ego = rig(6, batch=2)
    raw = emb(intrinsics, cam_to_ego, feat_hw=(7, 15), stride=8)
    assert isinstance(emb, InputEmbedding) and emb.out_dim == channels
    assert raw.shape == (2, 6, 7, 15, channels)
    assert torch.isfinite(raw).all()


def test_a_composite_s_parts_are_the_configs_of_the_group_s_own_options():
    """One name per embedding: each part of a composite is composed from the option of that name."""
    targets = option_targets("input_emb")
    composites = [name for name, target in targets.items() if target == f"{CompositeEmbedding.__module__}.CompositeEmbedding"]
    assert composites == ["cam_idx_fourier", "rays_cam_idx_fourier"]
    for name in composites:
        cfg = compose([f"input_emb={name}"])
        for part, node in cfg.input_emb.parts.items():
            alone = compose([f"input_emb={part}"]).input_emb
            assert OmegaConf.to_container(node, resolve=True) == OmegaConf.to_container(alone, resolve=True), (name, part)
    # a part is added from the command line as another option's config
    cfg = compose(["input_emb=cam_idx_fourier", "+input_emb@input_emb.parts.rays=rays"])
    emb = build_input_embedding(cfg.input_emb, num_cameras=6)
    assert emb.names == ["cam_idx", "fourier", "rays"] and emb.out_dim == 1 + 102 + 6
    assert composites == sorted(set(targets) - {"rays", "plucker", "cam_idx", "fourier", "petr"})


def test_a_composite_s_part_keeps_its_option_and_a_part_given_as_a_name_is_refused():
    cfg = compose(["input_emb=rays_cam_idx_fourier", "input_emb.parts.fourier.num_bands=4"])
    assert build_input_embedding(cfg.input_emb, num_cameras=6).out_dim == 6 + 1 + 2 * (1 + 2 * 4)
    bad = compose(["input_emb=cam_idx_fourier", "input_emb.parts.fourier.num_bands=-2"])
    assert "input_emb.parts.fourier.num_bands=-2: must be an integer >= 0" in config_problems(bad)
    assert any(line.startswith("input_emb.parts=") and "must map each part's name to its config" in line
               for line in config_problems(compose(["input_emb=rays", "+input_emb.parts=[rays,fourier]"])))


def test_a_target_that_is_not_an_embedding_is_refused_naming_the_group():
    from helpers import compose
    from lara.geometry import BevGrid
    from lara.training.build import build_model

    def build(overrides):
        cfg = compose(["experiment=tiny", *overrides])  # tiny: no encoder pretraining before the refusal
        return build_model(cfg, num_cameras=6, grid=BevGrid.from_config(cfg.grid), num_outputs=1,
                           image_size=tuple(cfg.data.image_size))

    with pytest.raises(TypeError, match=r"input_emb._target_='torch.nn.Identity' built a Identity, not a "
                                        r"lara.embeddings.input.InputEmbedding"):
        build(["input_emb._target_=torch.nn.Identity"])
    with pytest.raises(TypeError, match=r"query._target_='torch.nn.Identity' built a Identity, not a "
                                        r"lara.embeddings.query.QueryEmbedding"):
        build(["query=coords", "query._target_=torch.nn.Identity"])


def test_composite_is_the_concatenation_of_its_parts():
    intrinsics, cam_to_ego = rig(3)
    emb = CompositeEmbedding(parts={"rays": RayEmbedding(3), "fourier": FourierEmbedding(3, num_bands=4)}, num_cameras=3)
    raw = emb(intrinsics, cam_to_ego, (5, 6))
    torch.testing.assert_close(raw[..., :6], RayEmbedding()(intrinsics, cam_to_ego, (5, 6)))
    torch.testing.assert_close(raw[..., 6:], FourierEmbedding(num_bands=4)(intrinsics, cam_to_ego, (5, 6)))


def test_composite_rejects_a_part_that_is_not_an_embedding_and_no_parts():
    with pytest.raises(TypeError, match="input_emb.parts.x built a Identity, not a lara.embeddings.input.InputEmbedding"):
        CompositeEmbedding(parts={"x": torch.nn.Identity()}, num_cameras=6)
    with pytest.raises(ValueError, match="input_emb.parts is empty"):
        CompositeEmbedding(parts={}, num_cameras=6)


def test_cam_idx_built_for_6_cameras_rejects_5():
    emb = CameraIndexEmbedding(num_cameras=6)
    intrinsics, cam_to_ego = rig(5)
    with pytest.raises(ValueError, match=r"intrinsics \(and images\) have 5 cameras.*num_cameras=6"):
        emb(intrinsics, cam_to_ego, (7, 15))


def test_cam_idx_gives_each_camera_its_own_constant():
    emb = CameraIndexEmbedding(num_cameras=3)
    raw = emb(*rig(3), (4, 5))[..., 0]  # [B, C, h, w]
    for c in range(3):
        assert (raw[:, c] == emb.values[c]).all()
    assert len(set(emb.values.tolist())) == 3


def test_fourier_input_follows_the_formula():
    emb = FourierEmbedding(num_bands=25)
    raw = emb(*rig(2), (28, 60))[0, 1]  # [h, w, 102]
    # Column axis (u): p = -1 + 2 u / (w - 1), bands linearly spaced in 1 .. w / 2 = 30.
    u = 7
    p = -1.0 + 2.0 * u / 59
    freqs = np.linspace(1.0, 30.0, 25)
    col = raw[3, u, 51:].numpy()
    np.testing.assert_allclose(col, np.concatenate([[p], np.sin(np.pi * freqs * p), np.cos(np.pi * freqs * p)]), atol=1e-5)
    assert raw[3, u, 0] == pytest.approx(-1.0 + 2.0 * 3 / 27)


def test_petr_points_lie_on_the_rays_at_the_fixed_depths():
    intrinsics, cam_to_ego = rig(2)
    emb = PetrEmbedding(num_depths=3, depth_min=2.0, depth_max=10.0, position_range=(-20, 20, -20, 20, -5, 5))
    raw = emb(intrinsics, cam_to_ego, (3, 4)).view(2, 2, 3, 4, 3, 3)  # [..., D, xyz]
    points = (raw + 1.0) / 2.0 * torch.tensor([40.0, 40.0, 10.0]) + torch.tensor([-20.0, -20.0, -5.0])
    rays = RayEmbedding()(intrinsics, cam_to_ego, (3, 4))
    o, d = rays[..., :3], rays[..., 3:]
    for i, depth in enumerate([2.0, 6.0, 10.0]):
        torch.testing.assert_close(points[..., i, :], o + depth * d, atol=1e-4, rtol=0)


def two_cameras_one_centre(case: str):
    """Camera A and a camera B with the same optical centre whose stride-8 cells see rays of A.

    'rolled': B is A mounted upside down (roll 180 deg): B's cell (i, j) sees A's (h-1-i, w-1-j).
    'shifted': B's principal point is 3 cells to the left (a crop of a wider sensor): B's
    cell (i, j) sees A's (i, j + 3) and the two views overlap on w - 3 columns.
    """
    h, w = 5, 8
    # Principal point midway between the pixels the cells see (cell j sees pixel 8 j): (8 (w-1)/2, 8 (h-1)/2).
    k = np.array([[40.0, 0.0, 8 * 3.5], [0.0, 40.0, 8 * 2], [0.0, 0.0, 1.0]])
    t = (1.2, -0.3, 1.6)
    pose_a = rigid_transform(camera_rotation(35.0, 2.0, 0.0), t)
    if case == "rolled":
        k_b, pose_b = k.copy(), rigid_transform(camera_rotation(35.0, 2.0, 180.0), t)
    else:
        k_b, pose_b = k.copy(), pose_a
        k_b[0, 2] -= 8 * 3
    intrinsics = torch.tensor(np.stack([k, k_b]), dtype=torch.float32)[None]
    cam_to_ego = torch.tensor(np.stack([pose_a, pose_b]), dtype=torch.float32)[None]
    return intrinsics, cam_to_ego, (h, w)


@pytest.mark.parametrize("case", ["rolled", "shifted"])
def test_two_cameras_sharing_an_optical_centre_give_the_same_ray_embedding_on_overlaps(case):
    intrinsics, cam_to_ego, (h, w) = two_cameras_one_centre(case)
    mlp_ray = torch.nn.Sequential(torch.nn.Linear(6, 16), torch.nn.GELU(), torch.nn.Linear(16, 16))
    emb = mlp_ray(RayEmbedding()(intrinsics, cam_to_ego, (h, w)))[0]  # [2, h, w, 16]
    a, b = emb[0], emb[1]
    if case == "rolled":
        torch.testing.assert_close(b, a.flip(0).flip(1), atol=1e-5, rtol=0)
    else:
        torch.testing.assert_close(b[:, : w - 3], a[:, 3:], atol=1e-5, rtol=0)
    # The generic Fourier embedding cannot see it: the same pixels get different codes.
    fourier = FourierEmbedding(num_bands=4)(intrinsics, cam_to_ego, (h, w))[0]
    same = fourier[1, :, : w - 3] if case == "shifted" else fourier[1]
    other = fourier[0, :, 3:] if case == "shifted" else fourier[0].flip(0).flip(1)
    assert (same - other).abs().max() > 0.5


# ----------------------------------------------------------------------------- BEV queries


@pytest.mark.parametrize(
    "name, channels", [("coords_radial", 3), ("coords", 2), ("fourier", 66), ("learned", 32)]
)
def test_each_query_config_gives_one_row_per_cell(name, channels):
    query = instantiate(OmegaConf.load(CONF / "query" / f"{name}.yaml"), grid_shape=(6, 4))
    table = query()
    assert query.out_dim == channels
    assert table.shape == (6 * 4, channels)


def test_coords_radial_query_is_equations_3_and_4():
    x, y = 5, 3
    table = CoordsRadialQuery(grid_shape=(x, y))().view(x, y, 3)
    for i in range(x):
        for j in range(y):
            qi, qj = 2 * i / (x - 1) - 1, 2 * j / (y - 1) - 1
            np.testing.assert_allclose(table[i, j].numpy(), [qi, qj, math.sqrt(qi**2 + qj**2)], atol=1e-6)
    # Row-major order: row i * Y + j is cell (i, j).
    flat = CoordsRadialQuery(grid_shape=(x, y))()
    np.testing.assert_allclose(flat[1 * y + 2, :2].numpy(), [2 * 1 / 4 - 1, 1.0], atol=1e-6)


def test_fourier_query_keeps_the_axes_on_a_non_square_grid():
    # Setting 1 is 400 x 200; the official Fourier query transposed x and y there.
    x, y = 8, 4
    table = FourierQuery(grid_shape=(x, y), num_bands=16)().view(x, y, 66)
    first, second = table[..., :33], table[..., 33:]
    # The first block depends on i only and encodes Q_coords[i, j]_i; the second on j only.
    assert torch.allclose(first, first[:, :1].expand_as(first))
    assert torch.allclose(second, second[:1].expand_as(second))
    np.testing.assert_allclose(first[:, 0, 0].numpy(), np.linspace(-1, 1, x), atol=1e-6)
    np.testing.assert_allclose(second[0, :, 0].numpy(), np.linspace(-1, 1, y), atol=1e-6)
    # Highest band at each axis's own Nyquist frequency: X / 2 along x, Y / 2 along y.
    p = -1.0 + 2.0 * 1 / (x - 1)
    assert first[1, 0, 16].item() == pytest.approx(math.sin(math.pi * (x / 2) * p), abs=1e-5)


def test_learned_query_has_x_times_y_times_32_parameters():
    query = LearnedQuery(grid_shape=(10, 7))
    assert sum(p.numel() for p in query.parameters()) == 10 * 7 * 32


def test_a_checkpoint_saved_with_the_parts_as_names_rebuilds_the_same_model():
    from lara.evaluation.evaluate_checkpoint import checkpoint_config
    from lara.geometry import BevGrid
    from lara.training.build import build_model

    cfg = compose(["experiment=tiny", "input_emb=cam_idx_fourier"])
    cfg.data.cache_dir = None  # its default needs Hydra's runtime
    saved = OmegaConf.to_container(cfg, resolve=True)
    parts = saved["input_emb"]["parts"]
    saved["input_emb"] = {"_target_": saved["input_emb"]["_target_"], "parts": ["cam_idx", "fourier"],  # as saved before
                          "options": {"cam_idx": {"init_std": parts["cam_idx"]["init_std"]}, "fourier": {"num_bands": 25}}}

    def build(c):
        return build_model(c, num_cameras=6, grid=BevGrid.from_config(c.grid), num_outputs=1,
                           image_size=tuple(c.data.image_size))

    torch.manual_seed(0)
    now = build(cfg)
    torch.manual_seed(0)
    rebuilt = build(checkpoint_config("old.ckpt", {"lara_config": saved}))
    assert rebuilt.input_embedding.names == ["cam_idx", "fourier"]
    rebuilt.load_state_dict(now.state_dict())  # strict: the same tensors under the same names
    for (k, a), (_, b) in zip(sorted(now.state_dict().items()), sorted(rebuilt.state_dict().items())):
        assert torch.equal(a, b), k
