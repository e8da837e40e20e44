"""Simple-BEV (Harley et al., ICRA 2023), camera-only: lift image features by sampling them at voxel centres.

    images [B, C, 3, H, W] --encoder (ResNet-101 layer2 + upsampled layer3, fused)--> [B*C, 512, H/8, W/8]
    --conv1x1--> F [B, C, f, h, w]                                          (f = feature_channels)
    voxel centres [X, Y, Z, 3] (ego metres) --project into every camera--> pixels + validity [B, C, P]
    bilinear sample of F at those pixels, mean over the cameras that see the voxel -> [B, f, X, Y, Z]
    fold the height into channels [B, f*Z, X, Y] --conv3x3 + InstanceNorm + GELU--> [B, bev_channels, X, Y]
    --ResNet-18 decoder with additive upsampling skips, segmentation head--> logits [B, T, X, Y]

There are no learned depths and no attention: the paper's point is that this parameter-free lifting,
with a big backbone, high-resolution images and the right training settings, matches the
depth-based and attention-based lifts (paper: Sec. 3 and Table 2).

Frames follow DESIGN.md: the voxel grid lives in the ego frame (x forward, y left, z up) over the
BevGrid cells; the official code builds it in the frame of a reference camera (its X right, Y down,
Z forward, official code: utils/vox.py, train_nuscenes.py), which is why its height axis is "Y".

The voxel functions (voxel_centres, project_to_cameras, in_image, sample_features, visible_points,
camera_average, lift_to_voxels) are module-level so tests can check the geometry directly.
"""

from __future__ import annotations

import numbers

import torch
import torch.nn.functional as F
from timm.models.resnet import BasicBlock, make_blocks
from torch import nn

from lara.geometry import BevGrid
from lara.model.bev_model import BevModel
from lara.model.resize import bilinear_resize

# A voxel closer to a camera's image plane than this (metres of depth), or behind it, gets no sample
# from that camera (official code: utils/vox.py keeps depth > 0 and divides by max(depth, 1e-6)).
MIN_DEPTH = 1e-3

# The official volume spans 10 m of height in 8 cells (train_nuscenes.py: Y = 8, YMIN, YMAX = -5, 5,
# scene centroid 1 m down), in the reference camera's frame (y down), CAM_FRONT at evaluation
# (nuscenesdataset.py: refcam_id=1): y_cam in [-4, 6]. CAM_FRONT sits 1.51 m above the ego origin
# (lara.data.simscenes.rig, one real nuScenes calibration), so in our ego frame (z up) that is
# z = 1.51 - y_cam in [-4.49, 5.51], rounded to [-4.5, 5.5]: 1.25 m cells.
PAPER_Z_BOUNDS = (-4.5, 5.5)
PAPER_Z_CELLS = 8


# ----------------------------------------------------------------------------- voxel geometry


def voxel_centres(grid: BevGrid, z_bounds, z_cells: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """[X, Y, Z, 3] ego-frame centres (metres) of the voxels over the BEV grid's cells.

    Voxel (i, j, k) is BEV cell (i, j) at height cell k: centre (x_min + (i + 0.5) res,
    y_min + (j + 0.5) res, z_min + (k + 0.5) (z_max - z_min) / z_cells).
    """
    grid = BevGrid.from_config(grid)
    nx, ny = grid.shape
    z_min, z_max = (float(z) for z in z_bounds)
    res, dz = grid.resolution, (z_max - z_min) / z_cells
    xs = grid.x_min + (torch.arange(nx, device=device, dtype=torch.float64) + 0.5) * res
    ys = grid.y_min + (torch.arange(ny, device=device, dtype=torch.float64) + 0.5) * res
    zs = z_min + (torch.arange(z_cells, device=device, dtype=torch.float64) + 0.5) * dz
    return torch.stack(torch.meshgrid(xs, ys, zs, indexing="ij"), dim=-1).to(dtype)


def project_to_cameras(points: torch.Tensor, intrinsics: torch.Tensor, cam_to_ego: torch.Tensor):
    """Pixel coordinates and depths of ego-frame points in every camera.

    points [P, 3], intrinsics [B, C, 3, 3], cam_to_ego [B, C, 4, 4] -> uv [B, C, P, 2] (column, row),
    depth [B, C, P] (metres along the optical axis). The depth is clamped to MIN_DEPTH before the
    division so points behind a camera get finite (meaningless) pixels: in_image marks them invalid.
    """
    # At least float32 and outside autocast: in bf16 a point 50 m away would land pixels off.
    dtype = torch.promote_types(intrinsics.dtype, torch.float32)
    with torch.autocast(device_type=intrinsics.device.type, enabled=False):
        points, intrinsics, cam_to_ego = points.to(dtype), intrinsics.to(dtype), cam_to_ego.to(dtype)
        ego_to_cam = torch.linalg.inv(cam_to_ego)  # [B, C, 4, 4]
        cam = torch.einsum("bcij,pj->bcpi", ego_to_cam[..., :3, :3], points) + ego_to_cam[..., None, :3, 3]  # [B, C, P, 3]
        depth = cam[..., 2]
        pix = torch.einsum("bcij,bcpj->bcpi", intrinsics, cam)  # [B, C, P, 3]
        uv = pix[..., :2] / depth.clamp(min=MIN_DEPTH).unsqueeze(-1)
    return uv, depth


def in_image(uv: torch.Tensor, depth: torch.Tensor, image_hw, min_depth: float = MIN_DEPTH) -> torch.Tensor:
    """[B, C, P] bool: in front of the camera (depth > min_depth) and inside its H x W image.

    Pixel (u, v) has its centre at integer (u, v), so the image covers (-0.5, W - 0.5) x (-0.5, H - 0.5)
    (the official code's bounds, utils/vox.py, there on the feature map's pixels).
    """
    h, w = image_hw
    u, v = uv.unbind(-1)
    return (depth > min_depth) & (u > -0.5) & (u < w - 0.5) & (v > -0.5) & (v < h - 0.5)


def sample_features(features: torch.Tensor, uv: torch.Tensor, stride: int, offset: float = 0.0) -> torch.Tensor:
    """Bilinear samples of each camera's feature map at image pixels.

    features [B, C, f, h, w], uv [B, C, P, 2] pixels -> [B, C, f, P]. Feature cell u sees pixel
    stride * u + offset (lara.geometry.feature_pixel_centres), so pixel p lies at continuous cell
    index (p - offset) / stride. With align_corners=True grid_sample puts -1 and +1 on the centres of
    the first and last cells, so index c maps to 2 c / (n - 1) - 1 and an integer index reads that
    cell exactly. Pixels inside the image but beyond the outermost cell centres (a half stride at
    the edges) read the edge cells (padding "border"), which see them; pixels outside the image are
    dropped by in_image, not here.
    """
    b, c, f, h, w = features.shape
    cells = (uv - offset) / stride  # [B, C, P, 2] continuous (column, row) cell index
    extent = cells.new_tensor([max(w - 1, 1), max(h - 1, 1)])
    # Off-image voxels can project far away; clamping keeps grid_sample's coordinates tame and
    # changes nothing (border padding reads the edge cell for anything beyond +-1).
    norm = (2.0 * cells / extent - 1.0).clamp(-2.0, 2.0)
    # Sampled in float32 (as in the official code): a bf16 grid would place samples up to 0.4 cells off on a 100-cell-wide map.
    dtype = torch.promote_types(features.dtype, torch.float32)
    with torch.autocast(device_type=features.device.type, enabled=False):
        out = F.grid_sample(
            features.reshape(b * c, f, h, w).to(dtype),
            norm.reshape(b * c, 1, -1, 2).to(dtype),
            mode="bilinear",
            padding_mode="border",
            align_corners=True,
        )  # [B*C, f, 1, P]
    return out.reshape(b, c, f, -1)


def visible_points(valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The points each camera sees, as indices padded to a common length.

    valid [B, C, P] bool -> index [B, C, N] (long), keep [B, C, N] (bool), N = the most points any
    one camera sees: index[b, c, :n] are the n points camera c of sample b sees, in increasing
    order, and keep marks them; the padding repeats point indices with keep False.
    """
    n = int(valid.sum(-1).max()) if valid.numel() else 0
    # A stable sort of "not seen" puts each row's seen points first, in their original order.
    index = torch.sort((~valid).to(torch.uint8), dim=-1, stable=True).indices[..., :n]  # [B, C, N]
    return index, valid.gather(-1, index)


def camera_average(samples: torch.Tensor, index: torch.Tensor, keep: torch.Tensor, num_points: int) -> torch.Tensor:
    """Mean over the cameras that see each point, zero where none does.

    samples [B, C, f, N] at the points `index` [B, C, N] (visible_points), keep [B, C, N] ->
    [B, f, num_points]. (The official code masks by |feature| > 0 per channel,
    utils/basic.reduce_masked_mean; the same where features are non-zero.)
    """
    b, c, f, n = samples.shape
    kept = samples * keep.unsqueeze(2).to(samples.dtype)  # padding adds zeros
    total = samples.new_zeros(b, f, num_points).scatter_add_(
        2, index.reshape(b, 1, c * n).expand(b, f, c * n), kept.transpose(1, 2).reshape(b, f, c * n))
    count = samples.new_zeros(b, 1, num_points).scatter_add_(
        2, index.reshape(b, 1, c * n), keep.reshape(b, 1, c * n).to(samples.dtype)).clamp(min=1)
    return total / count  # [B, f, P]


def lift_to_voxels(features, intrinsics, cam_to_ego, centres, image_hw, stride: int, offset: float = 0.0):
    """Image features -> voxel features: features [B, C, f, h, w], centres [..., 3] ego metres -> [B, f, ...].

    Each camera samples only the voxels it sees: on a 6-camera rig a camera sees about a quarter of
    them, and sampling every voxel in every camera, then masking, was nearly half of a CPU-twin
    train step (grid_sample forward and backward and the mask: 1.9 of 4.1 s, torch.profiler, batch
    4 x 6 x 56 x 120, 100 x 100 x 8 voxels, one thread). The samples and their mean are the same.
    """
    points = centres.reshape(-1, 3)
    uv, depth = project_to_cameras(points, intrinsics, cam_to_ego)  # [B, C, P, 2], [B, C, P]
    index, keep = visible_points(in_image(uv, depth, image_hw))  # [B, C, N]
    uv_seen = uv.gather(2, index.unsqueeze(-1).expand(*index.shape, 2))  # [B, C, N, 2]
    samples = sample_features(features, uv_seen, stride, offset)  # [B, C, f, N]
    voxels = camera_average(samples, index, keep, points.shape[0])  # [B, f, P]
    return voxels.reshape(*voxels.shape[:2], *centres.shape[:-1])


# ----------------------------------------------------------------------------- BEV decoder


class UpsamplingAdd(nn.Module):
    """Upsample (bilinear) to the skip's size, conv1x1 + InstanceNorm, add the skip (official code: nets/segnet.py)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.proj = nn.Sequential(nn.Conv2d(in_channels, out_channels, 1, bias=False), nn.InstanceNorm2d(out_channels))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        # To the skip's exact size rather than x2, so odd grid sizes come back unchanged; the same
        # as the official x2 (align_corners=False) when the sizes are even.
        x = bilinear_resize(x, skip.shape[-2:], align_corners=False)
        return self.proj(x) + skip


class SimpleBevDecoder(nn.Module):
    """[B, in_channels, X, Y] -> [B, num_outputs, X, Y]: the official Decoder with its segmentation head only.

        conv7x7/2 -> BN -> ReLU -> layer1 (1:2) -> layer2 (1:4) -> layer3 (1:8)      (ResNet-18, no maxpool)
        up to 1:4 + layer2 -> up to 1:2 + layer1 -> up to 1:1 + input -> conv3x3-IN-ReLU -> conv1x1

    Not lara.model.bev_cnn.BevDecoderCNN (Lift-Splat's): that one concatenates layer1 with upsampled
    layer3 and runs two conv3x3, then upsamples once; this one adds 1x1-projected upsamplings to
    every scale's skip, the input included (official code: nets/segnet.py, Decoder). The official
    center / offset / feature heads serve its instance losses and visualisation: left out.
    `width` scales the ResNet stages (64 = ResNet-18's).
    """

    def __init__(self, in_channels: int = 128, num_outputs: int = 1, width: int = 64):
        super().__init__()
        w = width
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, w, 7, stride=2, padding=3, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True)
        )
        stages, _ = make_blocks((BasicBlock,) * 3, channels=(w, 2 * w, 4 * w), block_repeats=(2, 2, 2), inplanes=w)
        (_, self.layer1), (_, self.layer2), (_, self.layer3) = stages
        self.up3 = UpsamplingAdd(4 * w, 2 * w)
        self.up2 = UpsamplingAdd(2 * w, w)
        self.up1 = UpsamplingAdd(w, in_channels)
        self.head = nn.Sequential(
            nn.Conv2d(in_channels, in_channels, 3, padding=1, bias=False),
            nn.InstanceNorm2d(in_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(in_channels, num_outputs, 1),
        )
        # The ResNet stages as torchvision's resnet18(zero_init_residual=True) builds them (official
        # code): He init, the last BN of each residual block at zero. The rest keeps PyTorch's
        # default init, as the official code's own layers do.
        for stage in (self.layer1, self.layer2, self.layer3):
            for m in stage.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                elif isinstance(m, BasicBlock):
                    m.zero_init_last()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1 = self.layer1(self.stem(x))  # [B, w, X/2, Y/2]
        x2 = self.layer2(x1)  # [B, 2w, X/4, Y/4]
        x3 = self.layer3(x2)  # [B, 4w, X/8, Y/8]
        up = self.up1(self.up2(self.up3(x3, x2), x1), x)  # [B, in_channels, X, Y]
        return self.head(up)  # [B, T, X, Y]


# ----------------------------------------------------------------------------- model


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name}={value!r}: must be a positive integer")
    return int(value)


class SimpleBEV(BevModel):
    """Camera-only Simple-BEV: [B, C, 3, H, W] images + calibration -> [B, num_outputs, X, Y] logits.

    encoder: a fused lara.model.image_encoder.ImageEncoder; the paper's is
    ImageEncoder('resnet101', out_channels=512) (ResNet-101 layer2 + upsampled layer3, two conv3x3).
    z_bounds, z_cells: the height range (metres, ego z up) and its cells (paper: 8 cells over 10 m).
    feature_channels: width of the conv1x1 after the encoder, i.e. of the voxel features;
    bev_channels: width of the height compressor's output and of the decoder's skip;
    both the official latent_dim (128). decoder_width: the ResNet-18 stage width (64).
    """

    def __init__(
        self,
        *,
        encoder: nn.Module,
        grid,
        num_outputs: int,
        num_cameras: int | None = None,
        image_size=None,
        z_bounds=PAPER_Z_BOUNDS,
        z_cells: int = PAPER_Z_CELLS,
        feature_channels: int = 128,
        bev_channels: int = 128,
        decoder_width: int = 64,
    ):
        super().__init__()
        grid = BevGrid.from_config(grid)
        num_outputs = _positive_int(num_outputs, "num_outputs")
        z_cells = _positive_int(z_cells, "z_cells")
        feature_channels = _positive_int(feature_channels, "feature_channels")
        bev_channels = _positive_int(bev_channels, "bev_channels")
        decoder_width = _positive_int(decoder_width, "decoder_width")
        try:
            z_bounds = tuple(float(z) for z in z_bounds)
        except (TypeError, ValueError):
            z_bounds = (z_bounds,)  # refused just below, by name
        if len(z_bounds) != 2 or not z_bounds[0] < z_bounds[1]:
            raise ValueError(f"z_bounds={list(z_bounds)}: must be [z_min, z_max] with z_min < z_max (metres, z up)")
        if getattr(encoder, "out_channels", None) is None:
            raise ValueError(
                "encoder: SimpleBEV samples one fused feature map; build the ImageEncoder with fuse=True "
                "(this one returns unfused maps, out_channels=None)"
            )
        self.grid = grid
        self.z_bounds, self.z_cells = z_bounds, z_cells
        self.num_cameras = num_cameras
        self.image_size = tuple(image_size) if image_size is not None else None

        self.encoder = encoder
        # official code: nets/segnet.py, Encoder_res101.depth_layer (512 -> latent_dim, with bias)
        self.feature_proj = nn.Conv2d(encoder.out_channels, feature_channels, 1)
        # Not saved: rebuilt from the grid and the z arguments, and moved with the module.
        self.register_buffer("voxels", voxel_centres(grid, z_bounds, z_cells), persistent=False)  # [X, Y, Z, 3]
        self.compressor = nn.Sequential(  # official code: nets/segnet.py, bev_compressor (rgb only)
            nn.Conv2d(feature_channels * z_cells, bev_channels, 3, padding=1, bias=False),
            nn.InstanceNorm2d(bev_channels),
            nn.GELU(),
        )
        self.decoder = SimpleBevDecoder(in_channels=bev_channels, num_outputs=num_outputs, width=decoder_width)

    def forward(self, images, intrinsics, cam_to_ego):
        self.check_inputs(images, intrinsics, cam_to_ego)
        b, c, _, h, w = images.shape
        feats = self.feature_proj(self.encoder(images.flatten(0, 1)))  # [B*C, f, h', w']
        feats = feats.reshape(b, c, *feats.shape[1:])  # [B, C, f, h', w']
        voxels = lift_to_voxels(
            feats, intrinsics, cam_to_ego, self.voxels, (h, w), self.encoder.stride, self.encoder.pixel_offset
        )  # [B, f, X, Y, Z]
        x, y = self.grid.shape
        # Height folded into channels, feature-major (channel f * Z + k), as the official code folds it.
        bev = voxels.permute(0, 1, 4, 2, 3).reshape(b, -1, x, y)  # [B, f*Z, X, Y]
        return self.decoder(self.compressor(bev))  # [B, T, X, Y]
