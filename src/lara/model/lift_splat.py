"""Lift-Splat (Philion and Fidler, ECCV 2020, "Lift, Splat, Shoot"), a plain nn.Module built from plain arguments.

    images [B, C, 3, H, W] --encoder--> F [B*C, c, h, w]                 (stride s: cell u sees pixel s u + offset)
    depthnet (1x1 conv) -> depth logits [B*C, D, h, w] (softmax over D) and context [B*C, Cc, h, w]
    lift:   outer product depth x context                              [B*C, D, h, w, Cc]
            every (camera, depth bin, cell) is the ego point cam_to_ego (d K^-1 [u, v, 1])   [B, C, D, h, w, 3]
    splat:  sum-pool the points' features into the BEV cells (z in z_bounds, one voxel)      [B, Cc, X, Y]
    shoot:  BevDecoderCNN (the ResNet-18 BEV encoder)                                        [B, T, X, Y]

The geometry lives in small functions a test can call directly: depth_values (the frustum's depths),
frustum_points (lift's 3-D points), lift (the outer product) and splat (the pooling).

Differences from the official code, all on purpose:
- The feature cell u sees pixel s u + encoder.pixel_offset (lara.geometry.feature_pixel_centres), where the
  official frustum spreads the cells over the image with linspace(0, W - 1, W / s) (official code:
  src/models.py create_frustum), i.e. cell u at u (W - 1) / (W / s - 1), about 16.7 u for W = 352, s = 16.
- No image-space augmentation matrix (post_rots / post_trans): our intrinsics already describe the resized image.
- A point's cell is floor((x - x_min) / res); the official code truncates towards zero (.long(), official code:
  src/models.py voxel_pooling), which keeps points up to one cell below x_min / y_min / z_min in the first cell.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from lara.geometry import BevGrid, feature_pixel_centres
from lara.model.bev_cnn import BevDecoderCNN
from lara.model.bev_model import BevModel

DEPTH_BINS = (4.0, 45.0, 1.0)  # (official code: src/train.py dbound; paper: 4 m to 45 m, 1 m apart)
Z_BOUNDS = (-10.0, 10.0)  # (official code: src/train.py zbound [-10, 10, 20]: one voxel)


# ----------------------------------------------------------------------------- geometry


def depth_values(depth_bins=DEPTH_BINS) -> torch.Tensor:
    """The D depths (metres) of the frustum: start, start + step, ... below stop, as torch.arange(*dbound) in
    the official frustum (official code: src/models.py create_frustum): (4, 45, 1) gives 4..44, D = 41.

    Each depth is the camera-frame z of its points (the official d * [u, v, 1] before K^-1), not a range
    along the ray."""
    bins = tuple(float(v) for v in depth_bins)
    if len(bins) != 3:
        raise ValueError(f"depth_bins={list(depth_bins)}: must be [start, stop, step] in metres, e.g. [4, 45, 1]")
    start, stop, step = bins
    if not (start > 0 and step > 0 and stop > start and all(math.isfinite(v) for v in bins)):
        raise ValueError(
            f"depth_bins={list(depth_bins)}: must be [start, stop, step] with 0 < start < stop and step > 0 (e.g. [4, 45, 1])"
        )
    return torch.arange(start, stop, step, dtype=torch.float64).float()


def frustum_points(intrinsics, cam_to_ego, feat_hw, stride: int, offset: float, depths) -> torch.Tensor:
    """Ego-frame points of every (camera, depth, feature cell): cam_to_ego (d K^-1 [u, v, 1]).

    intrinsics [B, C, 3, 3], cam_to_ego [B, C, 4, 4], depths [D], (u, v) = stride * cell + offset
    -> [B, C, D, h, w, 3].
    """
    h, w = feat_hw
    pix = feature_pixel_centres(h, w, stride, offset, device=intrinsics.device, dtype=intrinsics.dtype)  # [h, w, 2]
    homog = torch.cat([pix, torch.ones_like(pix[..., :1])], dim=-1)  # [h, w, 3]
    # K^-1 [u, v, 1] has camera z = 1, so scaling it by d puts the point at depth d (the official frustum's).
    rays = torch.einsum("bcij,hwj->bchwi", torch.linalg.inv(intrinsics), homog)  # [B, C, h, w, 3]
    cam = depths.to(rays).view(1, 1, -1, 1, 1, 1) * rays.unsqueeze(2)  # [B, C, D, h, w, 3]
    rot, trans = cam_to_ego[..., :3, :3], cam_to_ego[..., :3, 3]
    return torch.einsum("bcij,bcdhwj->bcdhwi", rot, cam) + trans[:, :, None, None, None, :]


def lift(depth_probs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
    """The outer product of the depth distribution and the context features of each cell:
    depth_probs [N, D, h, w], context [N, Cc, h, w] -> [N, D, h, w, Cc] (paper: Sec. 3.1, c_d = alpha_d c)."""
    return torch.einsum("ndhw,nchw->ndhwc", depth_probs, context)


def splat(points: torch.Tensor, features: torch.Tensor, grid: BevGrid, z_bounds=Z_BOUNDS) -> torch.Tensor:
    """Sum-pool point features into the BEV grid: points [B, P, 3], features [B, P, Cc] -> [B, Cc, X, Y].

    A point at (x, y, z) goes to cell (floor((x - x_min) / res), floor((y - y_min) / res)) when that cell
    exists and z_min <= z < z_max; the others are dropped. One z voxel, as the paper's, so no z axis is kept.

    The pooling is index_add_ (a scatter-add) rather than the official sort + cumulative-sum trick with its
    QuickCumsum backward (official code: src/tools.py): both give every cell the sum of its points, but
    index_add_ needs no sort, its backward (a gather) is as cheap as QuickCumsum's, and it adds the
    features themselves, where the trick's difference of running sums over all P points loses float32
    precision as P grows (P = 6 x 41 x 8 x 22 ~ 43 k points per sample at paper scale).
    """
    b, p, _ = points.shape
    x, y = grid.shape
    z_min, z_max = z_bounds
    i = torch.floor((points[..., 0] - grid.x_min) / grid.resolution).long()  # [B, P]
    j = torch.floor((points[..., 1] - grid.y_min) / grid.resolution).long()
    z = points[..., 2]
    kept = (i >= 0) & (i < x) & (j >= 0) & (j < y) & (z >= z_min) & (z < z_max)
    batch = torch.arange(b, device=points.device).view(b, 1)
    # Dropped points go to one extra row that is cut off afterwards: no data-dependent shapes (no GPU sync).
    dump = b * x * y
    flat = torch.where(kept, batch * (x * y) + i * y + j, torch.full_like(i, dump))  # [B, P]
    # Sums of hundreds of points per cell: accumulate in float32 at least, also under bf16 autocast.
    dtype = torch.promote_types(features.dtype, torch.float32)
    pooled = features.new_zeros(dump + 1, features.shape[-1], dtype=dtype)
    pooled.index_add_(0, flat.reshape(-1), features.reshape(b * p, -1).to(dtype))
    return pooled[:dump].view(b, x, y, -1).permute(0, 3, 1, 2)  # [B, Cc, X, Y]


# ----------------------------------------------------------------------------- model


class LiftSplat(BevModel):
    def __init__(
        self,
        *,
        encoder: nn.Module,
        grid,
        num_outputs: int,
        num_cameras: int | None = None,
        image_size=None,
        depth_bins=DEPTH_BINS,  # [start, stop, step] metres: D = 41 depths 4..44
        context_channels: int = 64,  # (official code: src/models.py LiftSplatShoot.camC)
        z_bounds=Z_BOUNDS,
        bev_width: int = 64,  # (official code: src/models.py BevEncode, resnet18's 64-wide stem)
        output_prior: float | None = None,
    ):
        super().__init__()
        grid = BevGrid.from_config(grid)
        if num_outputs < 1:
            raise ValueError(f"num_outputs (one per task) must be >= 1, got {num_outputs}")
        if getattr(encoder, "out_channels", None) is None:
            raise ValueError(
                "encoder.out_channels is None: Lift-Splat needs one fused feature map (ImageEncoder with fuse=True, "
                "e.g. ImageEncoder('efficientnet_b0', strides=(16, 32), out_channels=512))"
            )
        if int(context_channels) != context_channels or context_channels < 1:
            raise ValueError(f"context_channels={context_channels}: must be a positive integer (paper: 64)")
        if int(bev_width) != bev_width or bev_width < 1:
            raise ValueError(f"bev_width={bev_width}: must be a positive integer (paper: 64)")
        z_bounds = tuple(float(v) for v in z_bounds)
        if len(z_bounds) != 2 or not z_bounds[0] < z_bounds[1]:
            raise ValueError(f"z_bounds={list(z_bounds)}: must be [z_min, z_max] in metres with z_min < z_max (e.g. [-10, 10])")

        self.grid = grid
        self.z_bounds = z_bounds
        self.num_cameras = num_cameras
        self.image_size = tuple(image_size) if image_size is not None else None
        self.register_buffer("depths", depth_values(depth_bins), persistent=False)  # [D]
        self.context_channels = int(context_channels)

        self.encoder = encoder
        # (official code: src/models.py CamEncode.depthnet) D depth logits first, then Cc context features.
        self.depthnet = nn.Conv2d(encoder.out_channels, len(self.depths) + self.context_channels, kernel_size=1)
        self.bev_cnn = BevDecoderCNN(
            in_channels=self.context_channels, num_outputs=num_outputs, width=int(bev_width), output_prior=output_prior
        )
        # The image encoder runs channels-last, as in LaRa (lara.model.lara measures why); the BEV CNN
        # chooses its own layout (lara.model.bev_cnn).
        self.encoder.to(memory_format=torch.channels_last)
        self.depthnet.to(memory_format=torch.channels_last)

    # ------------------------------------------------------------------ forward

    def forward(self, images, intrinsics, cam_to_ego):
        self.check_inputs(images, intrinsics, cam_to_ego)
        b, c = images.shape[:2]
        d = len(self.depths)

        feats = self.encoder(images.flatten(0, 1).contiguous(memory_format=torch.channels_last))  # [B*C, c, h, w]
        h, w = feats.shape[-2:]
        x = self.depthnet(feats)  # [B*C, D + Cc, h, w]
        depth_probs = x[:, :d].softmax(dim=1)  # [B*C, D, h, w]
        lifted = lift(depth_probs, x[:, d:])  # [B*C, D, h, w, Cc]

        points = frustum_points(
            intrinsics, cam_to_ego, (h, w), self.encoder.stride, self.encoder.pixel_offset, self.depths
        )  # [B, C, D, h, w, 3]
        bev = splat(
            points.reshape(b, c * d * h * w, 3), lifted.reshape(b, c * d * h * w, -1), self.grid, self.z_bounds
        )  # [B, Cc, X, Y]
        return self.bev_cnn(bev)  # [B, T, X, Y]
