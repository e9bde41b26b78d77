"""1-D temporal U-Net over an action chunk, conditioned by FiLM (after Chi et al., Diffusion Policy).

The condition vector (observation features and the diffusion-step embedding) modulates every
residual block with a per-channel scale and bias. `down_dims` sets depth and width: (64, 128) with
kernel 3 is ~0.85M parameters (CPU budgets), (256, 512, 1024) with kernel 5 ~65M (paper budgets).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalStepEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, steps: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10_000) * torch.arange(half, device=steps.device) / (half - 1))
        angles = steps.float()[:, None] * freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class Conv1dBlock(nn.Sequential):
    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, groups: int):
        super().__init__(nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
                         nn.GroupNorm(groups, out_channels), nn.Mish())


class FiLMResidualBlock(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, cond_dim: int, kernel_size: int, groups: int):
        super().__init__()
        self.conv1 = Conv1dBlock(in_channels, out_channels, kernel_size, groups)
        self.conv2 = Conv1dBlock(out_channels, out_channels, kernel_size, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_channels))
        self.skip = nn.Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        out = self.conv1(x) * scale + bias
        return self.conv2(out) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    def __init__(self, action_dim: int, cond_dim: int, down_dims: tuple[int, ...] = (64, 128),
                 step_embed_dim: int = 64, kernel_size: int = 3, groups: int = 8):
        super().__init__()
        self.step_embedding = nn.Sequential(
            SinusoidalStepEmbedding(step_embed_dim), nn.Linear(step_embed_dim, 4 * step_embed_dim), nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim))
        full_cond = cond_dim + step_embed_dim
        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (d_in, d_out) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([
                FiLMResidualBlock(d_in, d_out, full_cond, kernel_size, groups),
                FiLMResidualBlock(d_out, d_out, full_cond, kernel_size, groups),
                nn.Identity() if last else nn.Conv1d(d_out, d_out, 3, stride=2, padding=1)]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([FiLMResidualBlock(mid, mid, full_cond, kernel_size, groups) for _ in range(2)])
        self.up = nn.ModuleList()
        # As in Diffusion Policy: one upsampling per downsampling; the full-resolution skip is unused.
        for d_out, d_in in zip(reversed(down_dims[:-1]), reversed(down_dims[1:]), strict=True):
            self.up.append(nn.ModuleList([
                FiLMResidualBlock(2 * d_in, d_out, full_cond, kernel_size, groups),
                FiLMResidualBlock(d_out, d_out, full_cond, kernel_size, groups),
                nn.ConvTranspose1d(d_out, d_out, 4, stride=2, padding=1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, groups),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, noisy_actions: torch.Tensor, steps: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """noisy_actions (B, T, A), steps (B,), cond (B, cond_dim) -> prediction (B, T, A)."""
        cond = torch.cat([self.step_embedding(steps), cond], dim=-1)
        x = noisy_actions.transpose(1, 2)
        horizon = x.shape[-1]
        skips = []
        for block1, block2, downsample in self.down:
            x = block2(block1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, cond)
        for block1, block2, upsample in self.up:
            skip = skips.pop()
            x = upsample(block2(block1(torch.cat([x[..., :skip.shape[-1]], skip], dim=1), cond), cond))
        return self.final(x[..., :horizon]).transpose(1, 2)
