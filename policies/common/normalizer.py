"""Min-max normalisation of low-dimensional keys to [-1, 1], stored as buffers in the checkpoint."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class Normalizer(nn.Module):
    # Dimensions whose range is below this are left centred, not blown up.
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
            span = (high - low).clamp_min(self.MIN_RANGE)
            getattr(self, f"{key}_scale").copy_(2.0 / span)
            getattr(self, f"{key}_offset").copy_(-1.0 - 2.0 * low / span)

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return x * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")
