"""Multi-head attention blocks of LaRa (supplementary, "Attention modules").

All attention goes through F.scaled_dot_product_attention. The attention weights are only
materialised when a caller asks for them (return_attention=True, for analysis): the decoder
of the paper config would otherwise hold 40,000 x 256 x 16 weights per sample. The one
exception is query competition (CompetitionOverQueries, slot-attention style), which SDPA
cannot compute: it always materialises its [B, H, Lq, Lk] weights.

Shapes: B batch, Lq queries, Lk keys, H heads, D = inner width, Dh = D / H.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


def check_heads(heads: int, width: int, heads_key: str, width_key: str) -> None:
    """Fail clearly when a head count does not split a width into equal heads."""
    if heads < 1 or width % heads != 0:
        raise ValueError(f"{heads_key}={heads} does not divide {width_key}={width}")


def attention_weights(q: torch.Tensor, k: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """softmax(q k^T / sqrt(Dh) + bias): q [B, H, Lq, Dh], k [B, H, Lk, Dh] -> [B, H, Lq, Lk].

    The explicit reference of what SDPA computes; used only when weights are requested.
    """
    logits = q @ k.transpose(-2, -1) * q.shape[-1] ** -0.5
    if bias is not None:
        logits = logits + bias
    return logits.softmax(dim=-1)


def competitive_attention_weights(
    q: torch.Tensor, k: torch.Tensor, bias: torch.Tensor | None = None, eps: float = 1e-8
) -> torch.Tensor:
    """Slot-attention weights: q [B, H, Lq, Dh], k [B, H, Lk, Dh] -> [B, H, Lq, Lk].

    The softmax runs over the queries (axis Lq), so the queries compete for each key: a key's
    attention is shared out among them and sums to 1. Each query then takes the weighted mean of
    the keys it won (renormalised over Lk), so its row still sums to 1. Locatello et al. 2020.
    """
    logits = q @ k.transpose(-2, -1) * q.shape[-1] ** -0.5
    if bias is not None:
        logits = logits + bias
    shares = logits.softmax(dim=-2) + eps  # [B, H, Lq, Lk]: sums to 1 (+ Lq eps) over Lq
    return shares / shares.sum(dim=-1, keepdim=True)


class SoftmaxOverKeys(nn.Module):
    """Ordinary attention: each query's softmax over the keys, through SDPA unless the weights are
    asked for (return_attention, then the explicit attention_weights)."""

    def forward(self, q, k, v, bias=None, return_attention: bool = False):
        # q [B, H, Lq, Dh], k, v [B, H, Lk, Dh] -> out [B, H, Lq, Dh], weights [B, H, Lq, Lk] or None
        if not return_attention:
            return F.scaled_dot_product_attention(q, k, v, attn_mask=bias), None
        weights = attention_weights(q, k, bias)
        return weights @ v, weights


class CompetitionOverQueries(nn.Module):
    """Slot-attention style: the queries compete for each key (competitive_attention_weights).
    SDPA cannot compute it, so its weights are always materialised."""

    def forward(self, q, k, v, bias=None, return_attention: bool = False):
        weights = competitive_attention_weights(q, k, bias)  # [B, H, Lq, Lk]
        return weights.to(v.dtype) @ v, weights


class PerQueryTemperature(nn.Module):
    """A learned temperature per query (exp of a parameter, 1 at init) that multiplies that
    query's logits in every head."""

    def __init__(self, num_queries: int):
        super().__init__()
        self.log_temperature = nn.Parameter(torch.zeros(num_queries, 1))  # [Lq, 1]

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return q * self.log_temperature.exp().to(q.dtype)  # [B, H, Lq, Dh] * [Lq, 1]


class LogitScale(nn.Module):
    """One learned scale (exp of a parameter, `init` at init) that multiplies every logit, so that
    the attention can start sharp instead of near-uniform."""

    def __init__(self, init: float):
        super().__init__()
        if not init > 0:
            raise ValueError(f"attention logit_scale must be > 0 (or None: off), got {init}")
        self.log_logit_scale = nn.Parameter(torch.tensor(float(init)).log())  # []

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return q * self.log_logit_scale.exp().to(q.dtype)


class MultiHeadAttention(nn.Module):
    """Attention of queries [B, Lq, query_dim] over a context [B, Lk, context_dim].

    Q, K, V are projected to `dim` (d_model of the paper) split into `heads`; the output is
    projected back to query_dim. `bias` is an additive logit bias broadcastable to
    [B, H, Lq, Lk] (the azimuth prior).

    The options are parts, not flags: `weighting` turns logits into weights and mixes the values
    (SoftmaxOverKeys, the default, or CompetitionOverQueries); each of `query_scales`
    (PerQueryTemperature, LogitScale) multiplies q, hence the logits, in turn.
    """

    def __init__(
        self,
        *,
        query_dim: int,
        context_dim: int,
        heads: int,
        dim: int | None = None,
        weighting: nn.Module | None = None,
        query_scales: Sequence[nn.Module] = (),
    ):
        super().__init__()
        dim = query_dim if dim is None else dim
        if dim % heads != 0:
            raise ValueError(f"attention heads={heads} does not divide its width dim={dim}")
        self.heads = heads
        self.weighting = SoftmaxOverKeys() if weighting is None else weighting
        self.query_scales = nn.ModuleList(query_scales)
        self.to_q = nn.Linear(query_dim, dim)
        self.to_k = nn.Linear(context_dim, dim)
        self.to_v = nn.Linear(context_dim, dim)
        self.to_out = nn.Linear(dim, query_dim)
        self.register_load_state_dict_pre_hook(_load_old_scale_names)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        # [B, L, D] -> [B, H, L, Dh]
        b, n, d = x.shape
        return x.view(b, n, self.heads, d // self.heads).transpose(1, 2)

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor,
        bias: torch.Tensor | None = None,
        return_attention: bool = False,
    ):
        q, k, v = self._split(self.to_q(x)), self._split(self.to_k(context)), self._split(self.to_v(context))
        for scale in self.query_scales:
            q = scale(q)
        if bias is not None:
            bias = bias.to(q.dtype)  # under autocast q is bf16/fp16; SDPA kernels want the mask to match
        out, weights = self.weighting(q, k, v, bias, return_attention)  # [B, H, Lq, Dh], [B, H, Lq, Lk] | None
        b, h, n, dh = out.shape
        out = self.to_out(out.transpose(1, 2).reshape(b, n, h * dh))  # [B, Lq, query_dim]
        return (out, weights) if return_attention else out


def _load_old_scale_names(module, state_dict, prefix, *args):
    """A checkpoint saved when the scales were MultiHeadAttention's own parameters
    (`attn.log_temperature`) loads into the parts (`attn.query_scales.0.log_temperature`): each
    part's parameter kept the name it had there."""
    for i, scale in enumerate(module.query_scales):
        for name, _ in scale.named_parameters():
            if prefix + name in state_dict:
                state_dict[f"{prefix}query_scales.{i}.{name}"] = state_dict.pop(prefix + name)


class FeedForward(nn.Module):
    """Linear -> GELU -> Linear with hidden width mlp_ratio * dim (ratio 1 in the official code)."""

    def __init__(self, dim: int, mlp_ratio: float = 1.0):
        super().__init__()
        hidden = max(1, int(round(dim * mlp_ratio)))
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class CrossAttentionBlock(nn.Module):
    """Pre-LN cross-attention followed by a pre-LN residual MLP.

        x := Attn(LN(x), LN(context)) [+ x if residual]
        x := MLP(LN(x)) + x

    residual=True for the latent <- input block; the paper's decoder (BEV query <- latents)
    uses residual=False, because a segmentation feature is not a residual of coordinates.
    `weighting` and `query_scales` are MultiHeadAttention's parts.
    """

    def __init__(
        self,
        *,
        query_dim: int,
        context_dim: int,
        heads: int,
        dim: int | None = None,
        mlp_ratio: float = 1.0,
        residual: bool = True,
        weighting: nn.Module | None = None,
        query_scales: Sequence[nn.Module] = (),
    ):
        super().__init__()
        self.residual = residual
        self.norm_query = nn.LayerNorm(query_dim)
        self.norm_context = nn.LayerNorm(context_dim)
        self.attn = MultiHeadAttention(query_dim=query_dim, context_dim=context_dim, heads=heads, dim=dim,
                                       weighting=weighting, query_scales=query_scales)
        self.norm_mlp = nn.LayerNorm(query_dim)
        self.mlp = FeedForward(query_dim, mlp_ratio)

    def forward(self, x, context, bias=None, return_attention: bool = False):
        out = self.attn(self.norm_query(x), self.norm_context(context), bias, return_attention)
        out, weights = out if return_attention else (out, None)
        x = out + x if self.residual else out
        x = self.mlp(self.norm_mlp(x)) + x
        return (x, weights) if return_attention else x


class SelfAttentionBlock(nn.Module):
    """Pre-LN residual self-attention followed by a pre-LN residual MLP."""

    def __init__(self, *, dim: int, heads: int, mlp_ratio: float = 1.0):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.attn = MultiHeadAttention(query_dim=dim, context_dim=dim, heads=heads)
        self.norm_mlp = nn.LayerNorm(dim)
        self.mlp = FeedForward(dim, mlp_ratio)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # One LayerNorm for Q, K and V: they are the same tensor (paper: LN(latents) three times).
        y = self.norm(x)
        x = self.attn(y, y) + x
        return self.mlp(self.norm_mlp(x)) + x
