"""BEV CNN: the Lift-Splat encoder-decoder (ResNet-18 layers 1..3, not pretrained) on the BEV map.

    conv7x7/2 -> BN -> ReLU -> layer1 (1:2) -> layer2 (1:4) -> layer3 (1:8)
    up to layer1's size + concat layer1 -> double conv -> up to the input size -> conv3x3 -> conv1x1

The upsamplings go to the exact size of their target rather than fixed x4 / x2 factors so any
X x Y (odd, not divisible by 8) comes back unchanged. `width` scales every stage (64 = LSS).
"""

from __future__ import annotations

import math

import torch
from timm.models.resnet import BasicBlock, make_blocks
from torch import nn

from lara.model.resize import bilinear_resize


def _upsample(x: torch.Tensor, size) -> torch.Tensor:
    return bilinear_resize(x, size, align_corners=True)


# The memory layout of the convolutions, by width, measured on the 2-core CPU (oneDNN; forward +
# backward of this module, 2 threads, benchmarks/profile_step.py for the whole step): at width 64
# (the paper's and Lift-Splat's) NCHW takes 2.05-2.19 s at 200 x 200 where NHWC takes 2.94-3.10 s,
# because oneDNN's NHWC weight gradient of the wide 3 x 3 convolutions is slow; at widths 16 and 32
# (the CPU twins) NHWC is as fast or a little faster, and NCHW makes the CPU demo's whole step 19 % slower.
# On CUDA always NHWC (cuDNN's layout for bf16 tensor cores).
CHANNELS_LAST_BELOW_WIDTH = 64


class BevDecoderCNN(nn.Module):
    """[B, in_channels, X, Y] -> [B, num_outputs, X, Y] logits."""

    def __init__(self, in_channels: int = 256, num_outputs: int = 1, width: int = 64, output_prior: float | None = None):
        super().__init__()
        w = width
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, w, 7, stride=2, padding=3, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True)
        )
        # ResNet-18's layer1..layer3 (timm's blocks); timm's ResNet class fixes its stem at 64
        # channels, so the stages are built directly to let `width` shrink them.
        stages, _ = make_blocks((BasicBlock,) * 3, channels=(w, 2 * w, 4 * w), block_repeats=(2, 2, 2), inplanes=w)
        (_, self.layer1), (_, self.layer2), (_, self.layer3) = stages
        self.up1 = nn.Sequential(  # on concat(layer1, upsampled layer3)
            nn.Conv2d(w + 4 * w, 4 * w, 3, padding=1, bias=False),
            nn.BatchNorm2d(4 * w),
            nn.ReLU(inplace=True),
            nn.Conv2d(4 * w, 4 * w, 3, padding=1, bias=False),
            nn.BatchNorm2d(4 * w),
            nn.ReLU(inplace=True),
        )
        self.head = nn.Sequential(
            nn.Conv2d(4 * w, 2 * w, 3, padding=1, bias=False),
            nn.BatchNorm2d(2 * w),
            nn.ReLU(inplace=True),
            nn.Conv2d(2 * w, num_outputs, 1),
        )
        self._init_weights()
        self.channels_last_on_cpu = w < CHANNELS_LAST_BELOW_WIDTH
        if self.channels_last_on_cpu:
            self.to(memory_format=torch.channels_last)  # only 4-D conv weights change layout; state dicts load either way
        if output_prior is not None:
            # RetinaNet's prior init (Lin et al. 2017): the last conv's weights N(0, 0.01) and its bias
            # at the logit of the positive class's share, so every cell starts near that probability:
            # the first steps need not learn that most cells are empty. (He init of a 1 x 1 conv with
            # one output spreads the start logits by several units, whatever the bias.)
            if not 0.0 < output_prior < 1.0:
                raise ValueError(f"output_prior must be a probability in (0, 1), got {output_prior}")
            nn.init.normal_(self.head[-1].weight, std=0.01)
            nn.init.constant_(self.head[-1].bias, math.log(output_prior / (1.0 - output_prior)))

    def _init_weights(self) -> None:
        # As timm / torchvision ResNets: He init, and the last BN of each residual block at zero
        # (LSS used resnet18(zero_init_residual=True)).
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for m in self.modules():
            if isinstance(m, BasicBlock):
                m.zero_init_last()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # A convolution runs NHWC when its input or its weight is NHWC, so NCHW needs both (the weights
        # are set in __init__); on CUDA, NCHW weights are converted for each call, a small copy.
        layout = torch.channels_last if x.is_cuda or self.channels_last_on_cpu else torch.contiguous_format
        if layout == torch.channels_last:
            x = x.contiguous(memory_format=layout)
        # Otherwise the stem reads its input in the layout it comes in and NCHW starts at its output:
        # LaRa's decoder gives channels-last strides, and converting its 256 channels at full size
        # cost more than the stem (measured at 200 x 200, 2 threads, stem forward + backward: 347 ms
        # converted first, 207 ms as it comes, its 16x smaller output converted after).
        size = x.shape[-2:]
        x1 = self.layer1(self.stem(x).contiguous(memory_format=layout))  # [B, w, X/2, Y/2]
        x3 = self.layer3(self.layer2(x1))  # [B, 4w, X/8, Y/8]
        x = self.up1(torch.cat([x1, _upsample(x3, x1.shape[-2:])], dim=1))  # [B, 4w, X/2, Y/2]
        return self.head(_upsample(x, size))  # [B, T, X, Y]
