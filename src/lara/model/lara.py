"""LaRa: Latents and Rays (CoRL 2022), a plain nn.Module built from plain arguments.

    images [B, C, 3, H, W] --encoder--> F [B, C*h*w, c]
    geometry --input_embedding--> raw [B, C, h, w, r] --MLP_ray--> E [B, C*h*w, d]
    tokens = F (+) E                                              [B, C*h*w, c + d]
    latents [N, M] <- cross-attention(latents, tokens), residual    [B, N, M]
    L x self-attention blocks                                       [B, N, M]
    query_embedding [Xq*Yq, q] --MLP_bev--> Q [Xq*Yq, p]
    out <- cross-attention(Q, latents), NOT residual, + residual MLP [B, Xq*Yq, p]
    -> [B, p, Xq, Yq] -> (bilinear to X x Y) -> BEV CNN -> logits [B, T, X, Y]

Trainability options (all off in the paper configs): latent_init_std, residual_decoder, and the
azimuth prior (lara.model.azimuth_prior), an attention bias held as `azimuth_prior` when
azimuth_bias_kappa != 0 or azimuth_bias_learned, else None.

Argument errors name the argument (e.g. `decoder_heads=3 does not divide query_dim=16`);
lara.training.build translates them to the config keys the arguments come from.
Geometry-free symmetry breaking (also off by default): latent_init="orthogonal",
latent_competition (the latents compete for the tokens, slot-attention style),
latent_temperature (a learned temperature per latent in the input cross-attention), and
input_logit_scale / decoder_logit_scale (one learned scale of every logit of the input / decoder
cross-attention, started at the given value: sharp attention from the first step). Each is
built here as a part of its attention (lara.model.attention_layers).
"""

from __future__ import annotations

import torch
from torch import nn

from lara.geometry import BevGrid, downsampled_grid_shape
from lara.model.attention_layers import (CompetitionOverQueries, CrossAttentionBlock, LogitScale, PerQueryTemperature,
                                        SelfAttentionBlock, check_heads)
from lara.model.azimuth_prior import AzimuthPrior, load_old_prior_keys
from lara.model.bev_cnn import BevDecoderCNN
from lara.model.bev_model import BevModel
from lara.model.resize import bilinear_resize


def two_layer_mlp(in_dim: int, out_dim: int) -> nn.Sequential:
    """MLP_ray / MLP_bev: Linear -> GELU -> Linear."""
    return nn.Sequential(nn.Linear(in_dim, out_dim), nn.GELU(), nn.Linear(out_dim, out_dim))


LATENT_INITS = ("normal", "orthogonal")


def initial_latents(num_latents: int, latent_dim: int, init: str, std: float) -> torch.Tensor:
    """The initial latent array [N, M].

    normal: N(0, std) clamped to [-2, 2] (the official init, std 0.02).
    orthogonal: orthonormal rows (orthonormal columns when N > M), scaled so that the entries
    have the RMS std of the normal init; not clamped, which would undo the orthogonality.
    """
    if init == "normal":
        return torch.randn(num_latents, latent_dim).mul_(std).clamp_(-2.0, 2.0)
    if init == "orthogonal":
        # An orthogonal [N, M] matrix has RMS entry 1 / sqrt(max(N, M)).
        return nn.init.orthogonal_(torch.empty(num_latents, latent_dim)).mul_(std * max(num_latents, latent_dim) ** 0.5)
    raise ValueError(f"latent_init={init!r}: must be one of {list(LATENT_INITS)}")


def query_grid_shape(grid_shape: tuple[int, int], query_downsample: int) -> tuple[int, int]:
    """The shape of the BEV query grid: the output grid `query_downsample` times coarser (the
    query embedding is built for this shape before the model, so both read it here)."""
    return downsampled_grid_shape(grid_shape, query_downsample, "query_downsample")


class LaRa(BevModel):
    def __init__(
        self,
        *,
        encoder: nn.Module,
        input_embedding: nn.Module,
        query_embedding: nn.Module,
        grid: BevGrid,
        num_outputs: int,
        embed_dim: int = 128,
        num_latents: int = 256,
        latent_dim: int = 256,
        num_layers: int = 4,
        cross_heads: int = 32,
        self_heads: int = 16,
        decoder_heads: int = 16,
        mlp_ratio: float = 1.0,
        latent_init_std: float = 0.02,
        residual_decoder: bool = False,
        query_dim: int = 256,
        query_downsample: int = 1,
        bev_cnn_width: int = 64,
        output_prior: float | None = None,
        azimuth_bias_kappa: float = 0.0,
        azimuth_bias_learned: bool = False,
        latent_init: str = "normal",
        latent_competition: bool = False,
        latent_temperature: bool = False,
        input_logit_scale: float | None = None,
        decoder_logit_scale: float | None = None,
        num_cameras: int | None = None,
        image_size=None,
    ):
        super().__init__()
        grid = BevGrid.from_config(grid)
        check_heads(cross_heads, latent_dim, "cross_heads", "latent_dim")
        check_heads(self_heads, latent_dim, "self_heads", "latent_dim")
        check_heads(decoder_heads, query_dim, "decoder_heads", "query_dim")
        if num_outputs < 1:
            raise ValueError(f"num_outputs (one per task) must be >= 1, got {num_outputs}")
        x, y = grid.shape
        self.grid = grid
        self.query_shape = query_grid_shape(grid.shape, query_downsample)
        built_for = tuple(getattr(query_embedding, "grid_shape", self.query_shape))
        if built_for != self.query_shape:
            raise ValueError(
                f"query embedding was built for grid_shape={built_for} but grid {x} x {y} with "
                f"query_downsample={query_downsample} needs {self.query_shape}"
            )
        self.num_cameras = num_cameras
        self.image_size = tuple(image_size) if image_size is not None else None

        self.encoder = encoder
        self.input_embedding = input_embedding
        self.query_embedding = query_embedding
        self.mlp_ray = two_layer_mlp(input_embedding.out_dim, embed_dim)
        self.mlp_bev = two_layer_mlp(query_embedding.out_dim, query_dim)

        self.latents = nn.Parameter(initial_latents(num_latents, latent_dim, latent_init, latent_init_std))
        self.encoder_block = CrossAttentionBlock(
            query_dim=latent_dim,
            context_dim=encoder.out_channels + embed_dim,
            heads=cross_heads,
            mlp_ratio=mlp_ratio,
            residual=True,
            weighting=CompetitionOverQueries() if latent_competition else None,
            query_scales=[*([PerQueryTemperature(num_latents)] if latent_temperature else []),
                          *([LogitScale(input_logit_scale)] if input_logit_scale is not None else [])],
        )
        self.self_blocks = nn.ModuleList(
            SelfAttentionBlock(dim=latent_dim, heads=self_heads, mlp_ratio=mlp_ratio) for _ in range(num_layers)
        )
        self.decoder_block = CrossAttentionBlock(
            query_dim=query_dim,
            context_dim=latent_dim,
            heads=decoder_heads,
            mlp_ratio=mlp_ratio,
            residual=residual_decoder,
            query_scales=[LogitScale(decoder_logit_scale)] if decoder_logit_scale is not None else [],
        )
        self.bev_cnn = BevDecoderCNN(in_channels=query_dim, num_outputs=num_outputs, width=bev_cnn_width,
                                     output_prior=output_prior)

        self.azimuth_prior = None
        if azimuth_bias_learned or azimuth_bias_kappa != 0.0:
            query_grid = BevGrid(grid.x_min, grid.x_max, grid.y_min, grid.y_max, grid.resolution * query_downsample)
            self.azimuth_prior = AzimuthPrior(
                num_latents=num_latents, query_grid=query_grid, kappa=azimuth_bias_kappa, learned=azimuth_bias_learned
            )
        self.register_load_state_dict_pre_hook(load_old_prior_keys)  # checkpoints with the prior's old keys

        # The image encoder runs channels-last (NHWC): measured on the 2-core CPU with the demo sizes,
        # its forward + backward takes 0.049 s instead of 0.066 s (oneDNN), and cuDNN prefers NHWC for
        # bf16 convolutions too. Only the 4-D conv weights change layout; state dicts load either way.
        # The BEV CNN chooses its own layout (lara.model.bev_cnn).
        self.encoder.to(memory_format=torch.channels_last)

    # ------------------------------------------------------------------ forward

    def forward(self, images, intrinsics, cam_to_ego, return_attention: bool = False):
        self.check_inputs(images, intrinsics, cam_to_ego)
        b, c = images.shape[:2]

        feats = self.encoder(images.flatten(0, 1).contiguous(memory_format=torch.channels_last))  # [B*C, c, h, w]
        h, w = feats.shape[-2:]
        feats = feats.view(b, c, -1, h, w).permute(0, 1, 3, 4, 2).reshape(b, c * h * w, -1)  # [B, C*h*w, c]
        stride, offset = self.encoder.stride, self.encoder.pixel_offset  # cell u sees pixel stride * u + offset
        raw = self.input_embedding(intrinsics, cam_to_ego, feat_hw=(h, w), stride=stride, offset=offset)  # [B, C, h, w, r]
        rays = self.mlp_ray(raw).reshape(b, c * h * w, -1)  # [B, C*h*w, d]
        tokens = torch.cat([feats, rays], dim=-1)  # [B, C*h*w, c + d]

        prior = self.azimuth_prior
        input_bias = None if prior is None else prior.input_bias(intrinsics, cam_to_ego, (h, w), stride, offset)  # [B, 1, N, C*h*w]

        latents = self.latents.unsqueeze(0).expand(b, -1, -1)  # [B, N, M]
        out = self.encoder_block(latents, tokens, input_bias, return_attention)
        latents, input_attention = out if return_attention else (out, None)
        for block in self.self_blocks:
            latents = block(latents)

        queries = self.mlp_bev(self.query_embedding())  # [Xq*Yq, p]
        xq, yq = self.query_shape
        if queries.shape[0] != xq * yq:
            raise ValueError(f"query embedding gives {queries.shape[0]} queries, the grid needs {xq} x {yq}")
        queries = queries.unsqueeze(0).expand(b, -1, -1)  # [B, Xq*Yq, p]
        decoder_bias = None if prior is None else prior.decoder_bias()  # [Xq*Yq, N]
        out = self.decoder_block(queries, latents, decoder_bias, return_attention)
        bev, decoder_attention = out if return_attention else (out, None)

        bev = bev.reshape(b, xq, yq, -1).permute(0, 3, 1, 2)  # [B, p, Xq, Yq], channels-last strides
        if (xq, yq) != self.grid.shape:
            bev = bilinear_resize(bev, self.grid.shape, align_corners=False)
        logits = self.bev_cnn(bev)  # [B, T, X, Y]
        if return_attention:
            # feat_hw: the (h, w) of each camera's token grid, to unflatten the input attention's
            # C*h*w tokens (camera-major, then rows, then columns).
            return logits, {"input": input_attention, "decoder": decoder_attention, "feat_hw": (h, w)}
        return logits
