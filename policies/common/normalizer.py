"""Min-max normalisation of low-dimensional keys to [-1, 1], stored as buffers in the checkpoint."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class Normalizer(nn.Module):
    # Diffusion Policy's "limits" normaliser: a dimension whose range is below this is constant; it is
    # shifted to 0 (the middle of [-1, 1]) with unit scale rather than blown up.
    MIN_RANGE = 1e-4

    def __init__(self, dims: dict[str, int]):
        super().__init__()
        self.keys = tuple(dims)
        for key, dim in dims.items():
            self.register_buffer(f"{key}_offset", torch.zeros(dim))
            self.register_buffer(f"{key}_scale", torch.ones(dim))

    def fit(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        for key in self.keys:
            low = torch.as_tensor(stats[key]["min"], dtype=torch.float32)
            high = torch.as_tensor(stats[key]["max"], dtype=torch.float32)
            span = high - low
            constant = span < self.MIN_RANGE
            scale = torch.where(constant, torch.ones_like(span), 2.0 / span.clamp_min(self.MIN_RANGE))
            getattr(self, f"{key}_scale").copy_(scale)
            getattr(self, f"{key}_offset").copy_(torch.where(constant, -low, -1.0 - scale * low))

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return x * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")
