"""The memory layouts of a module's convolution weights."""

from __future__ import annotations

import torch


def conv_layouts(module: torch.nn.Module) -> set[str]:
    """"nhwc" and / or "nchw": one per layout among the module's conv weights, leaving out those
    contiguous in both (1 x 1 kernels, depthwise weights with one input channel)."""
    layouts = set()
    for m in module.modules():
        if isinstance(m, torch.nn.Conv2d):
            nchw, nhwc = m.weight.is_contiguous(), m.weight.is_contiguous(memory_format=torch.channels_last)
            if nchw != nhwc:
                layouts.add("nchw" if nchw else "nhwc")
    return layouts
