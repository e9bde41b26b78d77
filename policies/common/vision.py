"""Image encoders and augmentation. torchvision is not used (its PyPI build does not load beside
the CPU torch wheel), so the ResNet-18 is written out: the standard BasicBlock layout with
GroupNorm in place of BatchNorm, as Diffusion Policy does for EMA-friendly training.

Both encoders are Diffusion Policy's image pipeline around their backbone: images come in [0, 1]
and are mapped to [-1, 1], the range Diffusion Policy's image normaliser gives them, and features
leave through robomimic's VisualCore head: spatial-softmax keypoints, flattened, then a linear layer
to the feature size."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def crop_shape(image_size: tuple[int, int], fraction: float) -> tuple[int, int]:
    """(h, w) of the crop keeping `fraction` of each side."""
    return int(round(image_size[0] * fraction)), int(round(image_size[1] * fraction))


def _group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 16), channels)


class BasicBlock(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.norm1 = _group_norm(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.norm2 = _group_norm(out_channels)
        self.shortcut = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(nn.Conv2d(in_channels, out_channels, 1, stride, bias=False),
                                          _group_norm(out_channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.norm1(self.conv1(x)))
        return F.relu(self.norm2(self.conv2(out)) + self.shortcut(x))


class SpatialSoftmax(nn.Module):
    """Expected 2-D image coordinates of each of `keypoints` learned attention maps (Levine et al.)."""

    def __init__(self, in_channels: int, keypoints: int):
        super().__init__()
        self.project = nn.Conv2d(in_channels, keypoints, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.project(x)
        b, k, h, w = maps.shape
        attention = maps.flatten(2).softmax(-1).view(b, k, h, w)
        ys = torch.linspace(-1, 1, h, device=x.device)
        xs = torch.linspace(-1, 1, w, device=x.device)
        expected_x = (attention.sum(2) * xs).sum(-1)
        expected_y = (attention.sum(3) * ys).sum(-1)
        return torch.cat([expected_x, expected_y], dim=-1)


# robomimic's SpatialSoftmax num_kp in Diffusion Policy's image encoder.
KEYPOINTS = 32


class KeypointHead(nn.Module):
    """robomimic's VisualCore after the backbone: SpatialSoftmax keypoints, flattened, then Linear."""

    def __init__(self, in_channels: int, feature_dim: int, keypoints: int = KEYPOINTS):
        super().__init__()
        self.keypoints = SpatialSoftmax(in_channels, keypoints)
        self.linear = nn.Linear(2 * keypoints, feature_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(self.keypoints(x))


def image_range(images: torch.Tensor) -> torch.Tensor:
    """[0, 1] -> [-1, 1], Diffusion Policy's image range normaliser."""
    return images * 2.0 - 1.0


class ResNet18Encoder(nn.Module):
    def __init__(self, in_channels: int, feature_dim: int = 64):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(in_channels, 64, 7, 2, 3, bias=False), _group_norm(64), nn.ReLU(),
                                  nn.MaxPool2d(3, 2, 1))
        layers, channels = [], 64
        for out_channels, stride in ((64, 1), (128, 2), (256, 2), (512, 2)):
            layers += [BasicBlock(channels, out_channels, stride), BasicBlock(out_channels, out_channels, 1)]
            channels = out_channels
        self.layers = nn.Sequential(*layers)
        self.pool = KeypointHead(512, feature_dim)
        self.out_dim = feature_dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) in [0, 1] -> (N, feature_dim)."""
        return self.pool(self.layers(self.stem(image_range(images))))


class LightConvEncoder(nn.Module):
    """A few strided convolutions in place of the ResNet-18 (~0.06-0.3M parameters, for CPU budgets),
    with the same input range and keypoint head."""

    def __init__(self, in_channels: int, feature_dim: int = 64, channels: tuple[int, ...] = (16, 32, 64, 64)):
        super().__init__()
        layers, previous = [], in_channels
        for i, width in enumerate(channels):
            layers += [nn.Conv2d(previous, width, 3, 2 if i < len(channels) - 1 else 1, 1), _group_norm(width),
                       nn.Mish()]
            previous = width
        self.layers = nn.Sequential(*layers)
        self.pool = KeypointHead(previous, feature_dim)
        self.out_dim = feature_dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) in [0, 1] -> (N, feature_dim)."""
        return self.pool(self.layers(image_range(images)))


ENCODERS = {"resnet18": ResNet18Encoder, "light": LightConvEncoder}


def make_encoder(name: str, in_channels: int, feature_dim: int, channels: tuple[int, ...] | None = None) -> nn.Module:
    if name == "light":
        return LightConvEncoder(in_channels, feature_dim, *([tuple(channels)] if channels else []))
    if name == "resnet18":
        return ResNet18Encoder(in_channels, feature_dim)
    raise ValueError(f"unknown image encoder {name!r}; known: {', '.join(ENCODERS)}")


def crop(images: torch.Tensor, size: tuple[int, int], random: bool) -> torch.Tensor:
    """Random (training) or centre (evaluation) crop of (N, C, H, W) images; one offset per image."""
    n, _, h, w = images.shape
    ch, cw = size
    if (ch, cw) == (h, w):
        return images
    if not random:
        top, left = (h - ch) // 2, (w - cw) // 2
        return images[:, :, top:top + ch, left:left + cw]
    tops = torch.randint(0, h - ch + 1, (n,))
    lefts = torch.randint(0, w - cw + 1, (n,))
    rows = (tops[:, None] + torch.arange(ch))[:, None, :, None]
    cols = (lefts[:, None] + torch.arange(cw))[:, None, None, :]
    batch = torch.arange(n)[:, None, None, None]
    channels = torch.arange(images.shape[1])[None, :, None, None]
    return images[batch, channels, rows, cols]


def depth_to_unit(depth: torch.Tensor, depth_range: tuple[float, float]) -> torch.Tensor:
    """Metric depth to [0, 1] over the workspace range; no-return pixels (0) read as far (1)."""
    near, far = depth_range
    unit = ((depth - near) / (far - near)).clamp(0.0, 1.0)
    return torch.where(depth > 0, unit, torch.ones_like(unit))
