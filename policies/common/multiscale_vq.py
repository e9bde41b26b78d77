"""Multi-scale residual vector quantisation (VAR-style), shared by H3DP's visual representation
(Section 3.2, Algorithm 1) and CARP's action tokenizer (a 1-D sequence is a (1, L) map).

Each of M groups (H3DP's depth layers; one for CARP) has its own codebook Z_m (V x C) and
refiners phi_{m,k}; H3DP's N encoders run as one grouped convolution (layer m's channels are
group m), so N small encoders cost one batched pass instead of N separate ones.

Per group, with f_m = E_m(I_m) at the finest resolution (h_K, w_K) and the residual r = f_m:
    for k = 1..K:  z = Q(interpolate(r, h_k, w_k))            nearest codebook vector (Eq. 2)
                   h = phi_{m,k}(interpolate(z, h_K, w_K))
                   f̂_{m,k} = f̂_{m,k-1} + h ;  r = r - h
The residual is taken on sg(f_m), as in VAR: codebooks and refiners learn from the consistency loss
(Eq. 3), while features handed to the policy are f̂_k + f_m - sg(f_m): their value is f̂_k and
their gradient reaches the encoders too (straight-through), so the diffusion loss through f̂_K
trains the whole hierarchy (Eq. 5).

Three choices differ between the two users; the defaults are H3DP's (Eq. 2 and Appendix B): the L2
nearest code, bilinear upsampling and phi = a 3x3 conv. CARP's code looks codes up by cosine
similarity, upsamples bicubically and mixes phi(h) = (1 - r) h + r conv(h) with r = 0.5.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn


class MultiScaleOutput(NamedTuple):
    features: list[torch.Tensor]  # [f̂_1 .. f̂_K], each (B, M, C, h_K, w_K)
    consistency: torch.Tensor  # Eq. 3 summed over scales and groups (0 outside training)
    usage: dict[str, float]  # codebook perplexity per scale (training only)
    indices: list[torch.Tensor]  # token maps r_k, each (B, M, h_k, w_k); none without quantisation


class MultiScaleQuantizer(nn.Module):
    """Codebooks start from the first training batch's features, and codes that fall out of use are
    restarted from current features (the usual remedy for codebook collapse: without it the cpu
    budget's codebooks used 1-1.4 of 128 codes per scale, so f̂_k carried no information)."""

    USAGE_DECAY = 0.5
    DEAD_FRACTION = 0.03  # a code is dead when its usage share falls below 3% of the uniform 1/V

    def __init__(self, layers: int, channels: int, codebook_size: int, scales: tuple[tuple[int, int], ...],
                 beta: float, similarity: str = "l2", upsample: str = "bilinear", phi_ratio: float = 1.0,
                 quantize: bool = True):
        super().__init__()
        if similarity not in ("l2", "cosine"):
            raise ValueError(f"similarity must be l2 or cosine, got {similarity!r}")
        if upsample not in ("bilinear", "bicubic"):
            raise ValueError(f"upsample must be bilinear or bicubic, got {upsample!r}")
        self.layers, self.channels, self.scales, self.beta = layers, channels, tuple(scales), beta
        self.similarity, self.upsample, self.phi_ratio = similarity, upsample, phi_ratio
        self.quantizes = quantize
        self.codebooks = nn.Parameter(torch.randn(layers, codebook_size, channels) / channels ** 0.5)
        self.register_buffer("code_usage", torch.full((layers, codebook_size), 1.0 / codebook_size))
        self.register_buffer("initialised", torch.tensor(False))
        # phi_{m,k}: a light 3x3 conv per layer and scale, grouped over layers.
        self.refiners = nn.ModuleList([nn.Conv2d(layers * channels, layers * channels, 3, 1, 1, groups=layers)
                                       for _ in self.scales])

    def quantize(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, M, C, h, w) -> (nearest codebook vectors, same shape; indices (B, M, h, w)): the L2
        nearest code (Eq. 2) or the code of highest cosine similarity, in each layer's own codebook."""
        b, m, c, h, w = x.shape
        vectors = x.detach().permute(1, 0, 3, 4, 2).reshape(m, -1, c)  # (M, B*h*w, C)
        codebooks = self.codebooks.detach()
        if self.similarity == "cosine":
            similarity = torch.bmm(F.normalize(vectors, dim=-1), F.normalize(codebooks, dim=-1).transpose(1, 2))
            index = similarity.argmax(-1)
        else:
            index = torch.cdist(vectors, codebooks).argmin(-1)
        index = index.view(m, b, h, w).transpose(0, 1)
        return self.lookup(index), index

    def lookup(self, index: torch.Tensor) -> torch.Tensor:
        """Code indices (B, M, h, w) -> codebook vectors (B, M, C, h, w)."""
        b, m, h, w = index.shape
        flat = index.transpose(0, 1).reshape(m, -1, 1).expand(-1, -1, self.channels)
        codes = torch.gather(self.codebooks, 1, flat)  # (M, B*h*w, C)
        return codes.view(m, b, h, w, self.channels).permute(1, 0, 4, 2, 3)

    def refine(self, k: int, codes: torch.Tensor, out_size: tuple[int, int]) -> torch.Tensor:
        """Scale k's codes (B, M, C, h_k, w_k) -> its step phi_k(up(z)) at the finest size (B, M, C, h_K, w_K),
        phi_k(h) = (1 - r) h + r conv_k(h) (r = 1: the conv alone)."""
        b, m, c = codes.shape[:3]
        upsampled = F.interpolate(codes.flatten(0, 1), size=out_size, mode=self.upsample, align_corners=False)
        upsampled = upsampled.reshape(b, m * c, *out_size)
        step = (1.0 - self.phi_ratio) * upsampled + self.phi_ratio * self.refiners[k](upsampled)
        return step.view(b, m, c, *out_size)

    def decode(self, indices: list[torch.Tensor], out_size: tuple[int, int]) -> list[torch.Tensor]:
        """Token maps of scales 1..k -> [f̂_1 .. f̂_k] (what the features quantise to, from codes alone)."""
        accumulated, outputs = 0.0, []
        for k, index in enumerate(indices):
            accumulated = accumulated + self.refine(k, self.lookup(index), out_size)
            outputs.append(accumulated)
        return outputs

    def forward(self, features: torch.Tensor) -> MultiScaleOutput:
        """f (B, M, C, h_K, w_K) -> [f̂_1 .. f̂_K] for the policy, L_consistency, codebook usage, token maps."""
        b, m, c, h_k, w_k = features.shape
        target = features.detach()
        residual = target
        accumulated = torch.zeros_like(target)
        outputs, consistency, usage = [], features.new_zeros(()), {}
        inputs, indices = [], []
        for k, size in enumerate(self.scales):
            coarse = F.interpolate(residual.flatten(0, 1), size=size, mode="area").view(b, m, c, *size)
            if not self.quantizes:
                codes = coarse
            else:
                if self.training and not bool(self.initialised):
                    self._restart_codes(coarse.detach(), torch.ones(m, self.codebooks.shape[1], dtype=torch.bool,
                                                                    device=coarse.device))
                    self.initialised.fill_(True)
                codes, index = self.quantize(coarse)
                indices.append(index)
            step = self.refine(k, codes, (h_k, w_k))
            accumulated = accumulated + step
            residual = residual - step
            outputs.append(accumulated + features - target)  # value f̂_k, gradient also to the encoder
            if self.training:  # losses and code statistics are training-time work only
                consistency = consistency + F.mse_loss(accumulated, target) + self.beta * F.mse_loss(
                    features, accumulated.detach())
                if self.quantizes:
                    usage[f"perplexity_scale{k + 1}"] = _perplexity(index, self.codebooks.shape[1])
                    inputs.append(coarse.detach().permute(1, 0, 3, 4, 2).reshape(m, -1, c))
        if self.training and self.quantizes:
            self._track_usage(torch.cat(inputs, dim=1),
                              torch.cat([i.transpose(0, 1).reshape(m, -1) for i in indices], dim=1))
        return MultiScaleOutput(outputs, consistency * m, usage, indices)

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
        vectors = vectors.to(self.codebooks.dtype)  # under bf16/fp16 autocast the features are half precision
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
