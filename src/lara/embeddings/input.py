"""Input (camera-side) geometric embeddings: raw per-token features before MLP_ray.

Every embedding is an InputEmbedding, with one signature, so they can be swapped from the command line:

    emb = SomeEmbedding(num_cameras=C, **options)
    raw = emb(intrinsics [B, C, 3, 3], cam_to_ego [B, C, 4, 4], feat_hw=(h, w), stride=8, offset=0.0)
    raw: [B, C, h, w, emb.out_dim]

`intrinsics` are those of the images as fed to the encoder; feature cell u sees image pixel
stride * u + offset (lara.geometry.feature_pixel_centres), offset being the encoder's measured
receptive-field centre (ImageEncoder.pixel_offset).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import nn

from lara.geometry import camera_origins, ray_directions


class CameraCountError(ValueError):
    """An embedding tied to the rig's camera count was given another number of cameras."""


def check_geometry(intrinsics: torch.Tensor, cam_to_ego: torch.Tensor) -> None:
    if intrinsics.ndim != 4 or intrinsics.shape[-2:] != (3, 3):
        raise ValueError(f"intrinsics must be [B, C, 3, 3], got {list(intrinsics.shape)}")
    if cam_to_ego.ndim != 4 or cam_to_ego.shape[-2:] != (4, 4):
        raise ValueError(f"cam_to_ego must be [B, C, 4, 4], got {list(cam_to_ego.shape)}")
    if intrinsics.shape[:2] != cam_to_ego.shape[:2]:
        raise ValueError(
            f"intrinsics has [B, C] = {list(intrinsics.shape[:2])} but cam_to_ego has {list(cam_to_ego.shape[:2])}"
        )


def fourier_features(p: torch.Tensor, num_bands: int, max_freq: float) -> torch.Tensor:
    """[p, sin(pi f p) for f in bands, cos(pi f p) for f in bands], bands linear in 1..max_freq.

    p [...] -> [..., 1 + 2 * num_bands].
    """
    freqs = torch.linspace(1.0, max_freq, num_bands, device=p.device, dtype=p.dtype)
    angles = math.pi * p[..., None] * freqs  # [..., K]
    return torch.cat([p[..., None], angles.sin(), angles.cos()], dim=-1)


class InputEmbedding(nn.Module):
    """The interface of every input embedding (the module docstring's signature).

    A subclass sets `out_dim` (channels per feature cell) and implements `embed`, which gets
    checked geometry; `num_cameras` is the rig's camera count, which only an embedding with
    per-camera parameters (cam_idx) needs.
    """

    out_dim: int

    def __init__(self, num_cameras: int | None = None):
        super().__init__()

    def forward(self, intrinsics, cam_to_ego, feat_hw, stride: int = 8, offset: float = 0.0) -> torch.Tensor:
        check_geometry(intrinsics, cam_to_ego)
        return self.embed(intrinsics, cam_to_ego, tuple(feat_hw), stride, offset)  # [B, C, h, w, out_dim]

    def embed(self, intrinsics, cam_to_ego, feat_hw: tuple[int, int], stride: int, offset: float) -> torch.Tensor:
        raise NotImplementedError(f"{type(self).__name__} must implement embed()")


class RayEmbedding(InputEmbedding):
    """The paper's ray embedding t_k (+) d_k(x): camera centre and unit direction in ego (6 ch)."""

    out_dim = 6

    def embed(self, intrinsics, cam_to_ego, feat_hw, stride, offset):
        h, w = feat_hw
        dirs = ray_directions(intrinsics, cam_to_ego, h, w, stride, offset)  # [B, C, h, w, 3]
        origins = camera_origins(cam_to_ego)[:, :, None, None, :].expand_as(dirs)
        return torch.cat([origins, dirs], dim=-1)


class PluckerEmbedding(RayEmbedding):
    """Plücker line coordinates [o, d, o x d] of each ray (9 ch).

    The cross product is taken over the last axis explicitly: the official code called
    torch.cross without dim, which picks the first axis of size 3 (the batch when B = 3).
    """

    out_dim = 9

    def embed(self, intrinsics, cam_to_ego, feat_hw, stride, offset):
        rays = super().embed(intrinsics, cam_to_ego, feat_hw, stride, offset)  # [B, C, h, w, 6]
        origins, dirs = rays[..., :3], rays[..., 3:]
        moment = torch.linalg.cross(origins, dirs, dim=-1)
        return torch.cat([rays, moment], dim=-1)


class CameraIndexEmbedding(InputEmbedding):
    """One learned scalar per camera, broadcast over its feature cells (1 ch).

    Initialised N(0, init_std): std 1 as the official code (torch.randn); 0.02 re-runs tables
    measured before the official initialisation was adopted.
    """

    out_dim = 1

    def __init__(self, num_cameras: int, init_std: float = 1.0):
        super().__init__(num_cameras)
        if num_cameras is None or num_cameras < 1:
            raise ValueError(f"cam_idx embedding needs num_cameras >= 1, got {num_cameras}")
        self.num_cameras = num_cameras
        self.values = nn.Parameter(torch.randn(num_cameras) * float(init_std))

    def embed(self, intrinsics, cam_to_ego, feat_hw, stride, offset):
        b, c = intrinsics.shape[:2]
        if c != self.num_cameras:
            raise CameraCountError(
                f"cam_idx embedding: intrinsics (and images) have {c} cameras but the embedding was "
                f"built for num_cameras={self.num_cameras}"
            )
        h, w = feat_hw
        return self.values.view(1, c, 1, 1, 1).expand(b, c, h, w, 1)


class FourierEmbedding(InputEmbedding):
    """Fourier features of per-camera feature-cell coordinates in [-1, 1] (2 * (1 + 2K) ch).

    K = num_bands frequencies linearly spaced from 1 to max_freq, by default each axis's
    Nyquist frequency size / 2. The same for every camera: it cannot tell cameras apart.
    """

    def __init__(self, num_cameras: int | None = None, num_bands: int = 25, max_freq: float | None = None):
        super().__init__(num_cameras)
        self.num_bands = num_bands
        self.max_freq = max_freq
        self.out_dim = 2 * (1 + 2 * num_bands)

    def embed(self, intrinsics, cam_to_ego, feat_hw, stride, offset):
        b, c = intrinsics.shape[:2]
        h, w = feat_hw
        kw = dict(device=intrinsics.device, dtype=intrinsics.dtype)
        # Axis order (row v, column u), as the feature map is laid out.
        per_axis = []
        for size in (h, w):
            p = torch.linspace(-1.0, 1.0, size, **kw)
            max_freq = size / 2.0 if self.max_freq is None else self.max_freq
            per_axis.append(fourier_features(p, self.num_bands, max_freq))  # [size, 1 + 2K]
        rows = per_axis[0][:, None, :].expand(h, w, -1)
        cols = per_axis[1][None, :, :].expand(h, w, -1)
        feats = torch.cat([rows, cols], dim=-1)  # [h, w, out_dim]
        return feats.expand(b, c, h, w, self.out_dim)


class PetrEmbedding(InputEmbedding):
    """PETR-style 3-D positions: points o + t d along each unit ray at D fixed distances t.

    Each point is mapped to [-1, 1] by `position_range` = (x_min, x_max, y_min, y_max, z_min,
    z_max) in metres; the D points are concatenated (3 D ch).
    """

    def __init__(
        self,
        num_cameras: int | None = None,
        num_depths: int = 16,
        depth_min: float = 1.0,
        depth_max: float = 60.0,
        position_range: Sequence[float] = (-60.0, 60.0, -60.0, 60.0, -10.0, 10.0),
    ):
        super().__init__(num_cameras)
        if len(position_range) != 6:
            raise ValueError(f"petr position_range needs 6 values (x_min, x_max, ..., z_max), got {list(position_range)}")
        self.out_dim = 3 * num_depths
        self.register_buffer("depths", torch.linspace(depth_min, depth_max, num_depths), persistent=False)
        lo = torch.tensor([float(v) for v in position_range[0::2]])
        hi = torch.tensor([float(v) for v in position_range[1::2]])
        self.register_buffer("lo", lo, persistent=False)
        self.register_buffer("hi", hi, persistent=False)

    def embed(self, intrinsics, cam_to_ego, feat_hw, stride, offset):
        h, w = feat_hw
        dirs = ray_directions(intrinsics, cam_to_ego, h, w, stride, offset)  # [B, C, h, w, 3]
        origins = camera_origins(cam_to_ego)[:, :, None, None, None, :]  # [B, C, 1, 1, 1, 3]
        points = origins + self.depths.to(dirs)[:, None] * dirs[..., None, :]  # [B, C, h, w, D, 3]
        points = 2.0 * (points - self.lo) / (self.hi - self.lo) - 1.0
        return points.flatten(-2)


class CompositeEmbedding(InputEmbedding):
    """Several embeddings concatenated along channels, in the order given, e.g.
    parts={"rays": RayEmbedding(6), "cam_idx": CameraIndexEmbedding(6), "fourier": FourierEmbedding(6)}.

    Its config (conf/input_emb/rays_cam_idx_fourier.yaml) holds each part as that option's own
    config under `parts.<name>`; lara.training.build builds the parts, then this.
    """

    def __init__(self, parts: Mapping[str, InputEmbedding], num_cameras: int | None = None):
        super().__init__(num_cameras)
        if not parts:
            raise ValueError("input_emb.parts is empty: add at least one, e.g. +input_emb@input_emb.parts.rays=rays")
        for name, part in parts.items():
            if not isinstance(part, InputEmbedding):
                raise TypeError(f"input_emb.parts.{name} built a {type(part).__name__}, not a "
                                "lara.embeddings.input.InputEmbedding")
        self.names = list(parts)
        self.parts = nn.ModuleList(parts.values())  # [part i] -> state-dict keys parts.<i>.*
        self.out_dim = sum(p.out_dim for p in self.parts)

    def embed(self, intrinsics, cam_to_ego, feat_hw, stride, offset):
        return torch.cat([p.embed(intrinsics, cam_to_ego, feat_hw, stride, offset) for p in self.parts], dim=-1)
