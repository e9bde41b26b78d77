"""Multi-scale visual representation (Section 3.2, Algorithm 1).

Each encoded layer m has its own encoder E_m, codebook Z_m (V x C) and refiners phi_{m,k}. The N
encoders run as one grouped convolution (layer m's channels are group m), so N small encoders cost
one batched pass instead of N separate ones, and every layer is downsampled early.

Per layer, with f_m = E_m(I_m) at the finest resolution (h_K, w_K) and the residual r = f_m:
    for k = 1..K:  z = Q(interpolate(r, h_k, w_k))            nearest codebook vector (Eq. 2)
                   h = phi_{m,k}(interpolate(z, h_K, w_K))
                   f̂_{m,k} = f̂_{m,k-1} + h ;  r = r - h
The residual is taken on sg(f_m), as in VAR: codebooks and refiners learn from the consistency loss
(Eq. 3), while features handed to the policy are f̂_k + f_m - sg(f_m): their value is f̂_k and
their gradient reaches the encoders too (straight-through), so the diffusion loss through f̂_K
trains the whole hierarchy (Eq. 5).
"""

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
        features = self.net(layer_images.flatten(1, 2))
        features = F.adaptive_avg_pool2d(features, self.out_size)
        return features.view(b, m, self.out_channels, *self.out_size)


class MultiScaleQuantizer(nn.Module):
    """Codebooks start from the first training batch's features, and codes that fall out of use are
    restarted from current features (the usual remedy for codebook collapse: without it the cpu
    budget's codebooks used 1-1.4 of 128 codes per scale, so f̂_k carried no information)."""

    USAGE_DECAY = 0.5
    DEAD_FRACTION = 0.03  # a code is dead when its usage share falls below 3% of the uniform 1/V

    def __init__(self, layers: int, channels: int, codebook_size: int, scales: tuple[tuple[int, int], ...],
                 beta: float):
        super().__init__()
        self.layers, self.channels, self.scales, self.beta = layers, channels, tuple(scales), beta
        self.codebooks = nn.Parameter(torch.randn(layers, codebook_size, channels) / channels ** 0.5)
        self.register_buffer("code_usage", torch.full((layers, codebook_size), 1.0 / codebook_size))
        self.register_buffer("initialised", torch.tensor(False))
        # phi_{m,k}: a light 3x3 conv per layer and scale, grouped over layers.
        self.refiners = nn.ModuleList([nn.Conv2d(layers * channels, layers * channels, 3, 1, 1, groups=layers)
                                       for _ in self.scales])

    def quantize(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, M, C, h, w) -> (nearest codebook vectors, same shape; indices (B, M, h, w)), Eq. 2."""
        b, m, c, h, w = x.shape
        vectors = x.permute(1, 0, 3, 4, 2).reshape(m, -1, c)  # (M, B*h*w, C)
        distances = torch.cdist(vectors.detach(), self.codebooks.detach())  # L2, per layer's own codebook
        index = distances.argmin(-1)  # (M, B*h*w)
        codes = torch.gather(self.codebooks, 1, index.unsqueeze(-1).expand(-1, -1, c))
        codes = codes.view(m, b, h, w, c).permute(1, 0, 4, 2, 3)
        return codes, index.view(m, b, h, w).transpose(0, 1)

    def forward(self, features: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor, dict[str, float]]:
        """f (B, M, C, h_K, w_K) -> ([f̂_1 .. f̂_K] for the policy, L_consistency, codebook usage)."""
        b, m, c, h_k, w_k = features.shape
        target = features.detach()
        residual = target
        accumulated = torch.zeros_like(target)
        outputs, consistency, usage = [], features.new_zeros(()), {}
        inputs, indices = [], []
        for k, (size, refiner) in enumerate(zip(self.scales, self.refiners, strict=True)):
            coarse = F.interpolate(residual.flatten(0, 1), size=size, mode="area").view(b, m, c, *size)
            if self.training and not bool(self.initialised):
                self._restart_codes(coarse.detach(), torch.ones(m, self.codebooks.shape[1], dtype=torch.bool,
                                                                device=coarse.device))
                self.initialised.fill_(True)
            codes, index = self.quantize(coarse)
            upsampled = F.interpolate(codes.flatten(0, 1), size=(h_k, w_k), mode="bilinear", align_corners=False)
            step = refiner(upsampled.reshape(b, m * c, h_k, w_k)).view(b, m, c, h_k, w_k)
            accumulated = accumulated + step
            residual = residual - step
            outputs.append(accumulated + features - target)  # value f̂_k, gradient also to the encoder
            if self.training:  # losses and code statistics are training-time work only
                consistency = consistency + F.mse_loss(accumulated, target) + self.beta * F.mse_loss(
                    features, accumulated.detach())
                usage[f"perplexity_scale{k + 1}"] = _perplexity(index, self.codebooks.shape[1])
                inputs.append(coarse.detach().permute(1, 0, 3, 4, 2).reshape(m, -1, c))
                indices.append(index.transpose(0, 1).reshape(m, -1))
        if self.training:
            self._track_usage(torch.cat(inputs, dim=1), torch.cat(indices, dim=1))
        return outputs, consistency * m, usage

    @torch.no_grad()
    def _track_usage(self, vectors: torch.Tensor, index: torch.Tensor) -> None:
        """vectors (M, n, C) quantised this step and their codes (M, n): update usage, restart dead codes."""
        counts = F.one_hot(index, self.codebooks.shape[1]).float().sum(1)
        self.code_usage.mul_(self.USAGE_DECAY).add_((1 - self.USAGE_DECAY) * counts / counts.sum(-1, keepdim=True))
        dead = self.code_usage < self.DEAD_FRACTION / self.codebooks.shape[1]
        if dead.any():
            self._restart_codes(vectors, dead)

    @torch.no_grad()
    def _restart_codes(self, vectors: torch.Tensor, dead: torch.Tensor) -> None:
        """Set the dead codes of each layer to randomly chosen current input vectors."""
        if vectors.dim() == 5:  # (B, M, C, h, w) -> (M, n, C)
            vectors = vectors.permute(1, 0, 3, 4, 2).reshape(vectors.shape[1], -1, vectors.shape[2])
        for layer in range(self.layers):
            slots = dead[layer].nonzero().squeeze(1)
            if len(slots) == 0:
                continue
            pick = torch.randint(0, vectors.shape[1], (len(slots),), device=vectors.device)
            self.codebooks.data[layer, slots] = vectors[layer, pick] + 1e-3 * torch.randn_like(vectors[layer, pick])
            self.code_usage[layer, slots] = 1.0 / self.codebooks.shape[1]


def _perplexity(index: torch.Tensor, codebook_size: int) -> float:
    """exp(entropy) of code use, averaged over layers: 1 = one code used, V = all used evenly."""
    counts = F.one_hot(index.transpose(0, 1).reshape(index.shape[1], -1), codebook_size).float().sum(1)
    probs = counts / counts.sum(-1, keepdim=True)
    entropy = -(probs * probs.clamp_min(1e-12).log()).sum(-1)
    return float(entropy.exp().mean())
