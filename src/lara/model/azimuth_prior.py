"""The azimuth prior: an attention logit bias that gives each latent a direction around the car.

Latent j gets a home azimuth 2 pi j / N. The bias kappa * s * cos(azimuth - home_j) is added
to the logits of both cross-attentions: in the encoder for the azimuth of each token's ray, in
the decoder for the azimuth of each BEV query cell. It breaks the symmetry of near-identical
latents from the first step (docs/trainability.md). s is a saved scale in [0, 1] that a callback
can fade from 1 to 0 during training (lara.training.callbacks.AzimuthPriorFade); once it is 0
the bias is all zeros, the same attention as without the prior.

LaRa holds an AzimuthPrior when kappa != 0 or kappa is learned, else none.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from lara.geometry import BevGrid, ray_directions


def horizontal_unit(xy: torch.Tensor) -> torch.Tensor:
    """(cos a, sin a) of the azimuth a = atan2(y, x) of vectors [..., >=2]."""
    return F.normalize(xy[..., :2], dim=-1, eps=1e-6)


class AzimuthPrior(nn.Module):
    """kappa * s * cos(azimuth - home_j) for N latents and the cells of a BEV query grid.

    State: `kappa` (a parameter when learned, else a buffer) and `scale` (s, a buffer), both
    saved with the weights, so a faded prior stays faded when a checkpoint is evaluated.
    """

    def __init__(self, *, num_latents: int, query_grid: BevGrid, kappa: float, learned: bool = False):
        super().__init__()
        k = torch.tensor(float(kappa))
        if learned:
            self.kappa = nn.Parameter(k)
        else:
            self.register_buffer("kappa", k)
        self.register_buffer("scale", torch.ones(()))
        home = 2.0 * math.pi * torch.arange(num_latents) / num_latents
        self.register_buffer("latent_home", torch.stack([home.cos(), home.sin()], dim=-1), persistent=False)  # [N, 2]
        cells = torch.as_tensor(query_grid.cell_centres(), dtype=torch.float32).reshape(-1, 2)
        self.register_buffer("query_home", horizontal_unit(cells), persistent=False)  # [Xq*Yq, 2]

    def set_scale(self, s: float) -> None:
        """Multiply the bias by s (AzimuthPriorFade fades it from 1 to 0)."""
        if not 0.0 <= s <= 1.0:
            raise ValueError(f"azimuth prior scale must be in [0, 1], got {s}")
        self.scale.fill_(float(s))

    def bias(self, directions: torch.Tensor) -> torch.Tensor:
        """kappa * s * cos(azimuth(direction) - home_j): unit directions [..., L, 2] -> [..., N, L]."""
        return (self.kappa * self.scale) * (self.latent_home @ directions.transpose(-1, -2))

    def input_bias(self, intrinsics: torch.Tensor, cam_to_ego: torch.Tensor, feat_hw, stride: int,
                   offset: float) -> torch.Tensor:
        """The encoder cross-attention bias of the latents over the tokens: [B, 1 (heads), N, C*h*w].

        Token (u, v) looks along the ray through pixel (stride * u + offset, stride * v + offset),
        the same ray the input embedding is given."""
        b, c = intrinsics.shape[:2]
        h, w = feat_hw
        dirs = ray_directions(intrinsics, cam_to_ego, h, w, stride, offset).reshape(b, c * h * w, 3)
        return self.bias(horizontal_unit(dirs)).unsqueeze(1)

    def decoder_bias(self) -> torch.Tensor:
        """The decoder cross-attention bias of the query cells over the latents: [Xq*Yq, N]."""
        return self.bias(self.query_home).transpose(0, 1)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # A checkpoint without a saved scale was trained with the unfaded prior: scale 1.
        state_dict.setdefault(prefix + "scale", torch.ones(()))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


# The keys LaRa saved before the prior was its own module: `azimuth_kappa` and
# `azimuth_bias_scale`, present in every model (kappa 0 when the prior was off).
OLD_KEYS = {"azimuth_kappa": "azimuth_prior.kappa", "azimuth_bias_scale": "azimuth_prior.scale"}


def load_old_prior_keys(model: nn.Module, state_dict: dict, prefix: str, *args) -> None:
    """A load_state_dict pre-hook of LaRa: reads checkpoints saved with the OLD_KEYS.

    With a prior, the old keys are renamed to the prior's. Without one, they are dropped when
    they hold an unused prior (kappa 0); a checkpoint with kappa != 0 keeps its key, which then
    fails the load as unexpected: that model was trained with a prior.
    """
    if prefix + "azimuth_kappa" not in state_dict and prefix + "azimuth_bias_scale" not in state_dict:
        return
    if model.azimuth_prior is not None:
        for old, new in OLD_KEYS.items():
            if prefix + old in state_dict:
                state_dict[prefix + new] = state_dict.pop(prefix + old)
        return
    kappa = state_dict.get(prefix + "azimuth_kappa")
    if kappa is None or float(kappa) == 0.0:
        state_dict.pop(prefix + "azimuth_kappa", None)
        state_dict.pop(prefix + "azimuth_bias_scale", None)
