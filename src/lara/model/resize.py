"""Bilinear resizing of feature maps, kept eager under torch.compile.

torch 2.14's inductor lowers F.interpolate(mode="bilinear") through its decomposition into index
arithmetic, so its backward is an index_put with accumulation, which the CPU backend runs as
atomic adds. Measured on the 2-core CPU, forward + backward of one resize (2 threads):
[1, 256, 100, 100] -> 200 x 200 (the BEV CNN's last): eager 48 ms, compiled 160 ms (NCHW);
[1, 256, 25, 25] -> 100 x 100: eager 6 ms, compiled 38 ms. So the resize runs as the eager
ATen kernel (a graph break under compile; the same values and gradient either way).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


@torch.compiler.disable
def bilinear_resize(x: torch.Tensor, size, align_corners: bool) -> torch.Tensor:
    """[N, C, h, w] -> [N, C, *size], bilinear (F.interpolate), never traced by torch.compile."""
    return F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=align_corners)
