"""H3DP's layer encoders E_m (Section 3.2): N VQGAN-style encoders run as one grouped convolution
(layer m's channels are group m), so N small encoders cost one batched pass instead of N separate
ones, and every layer is downsampled early. Their features go to the shared multi-scale quantiser
(`policies.common.multiscale_vq`)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _norm(channels: int, groups: int) -> nn.GroupNorm:
    # Groups never straddle two layers: each layer's channels are split into the same number of groups.
    per_layer = 8 if (channels // groups) % 8 == 0 else 1
    return nn.GroupNorm(groups * per_layer, channels)


class GroupedResBlock(nn.Module):
    def __init__(self, channels: int, groups: int):
        super().__init__()
        self.block = nn.Sequential(_norm(channels, groups), nn.SiLU(),
                                   nn.Conv2d(channels, channels, 3, 1, 1, groups=groups),
                                   _norm(channels, groups), nn.SiLU(),
                                   nn.Conv2d(channels, channels, 3, 1, 1, groups=groups))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.block(x)


class LayeredEncoder(nn.Module):
    """N VQGAN-style encoders (stride-2 convs, residual blocks, GroupNorm, SiLU) as grouped convs."""

    # Channels-last: on a CPU, oneDNN's weight gradient of the first grouped conv (4 input channels per
    # group) is ~50x slower in NCHW than in NHWC, most of an H3DP training step; the same convolutions,
    # the same results to float rounding. bench/grouped_conv_layout.py times both.
    memory_format = torch.channels_last

    def __init__(self, layers: int, in_channels: int, widths: tuple[int, ...], out_channels: int,
                 out_size: tuple[int, int]):
        super().__init__()
        g = layers
        modules: list[nn.Module] = [nn.Conv2d(g * in_channels, g * widths[0], 3, 2, 1, groups=g)]
        for previous, width in zip(widths[:-1], widths[1:], strict=True):
            modules += [nn.Conv2d(g * previous, g * width, 3, 2, 1, groups=g), GroupedResBlock(g * width, g)]
        modules += [_norm(g * widths[-1], g), nn.SiLU(), nn.Conv2d(g * widths[-1], g * out_channels, 1, groups=g)]
        self.net = nn.Sequential(*modules)
        self.layers, self.out_channels, self.out_size = layers, out_channels, out_size

    def forward(self, layer_images: torch.Tensor) -> torch.Tensor:
        """(B, M, C_in, H, W) -> f (B, M, C, h_K, w_K)."""
        b, m = layer_images.shape[:2]
        features = self.net(layer_images.flatten(1, 2).contiguous(memory_format=self.memory_format))
        features = F.adaptive_avg_pool2d(features, self.out_size).contiguous()
        return features.view(b, m, self.out_channels, *self.out_size)
