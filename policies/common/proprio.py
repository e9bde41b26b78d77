"""Proprioception dropout and p-masking: levers against the proprioceptive shortcut.

Given proprioception, an image policy at a small budget can fit its demonstrations without reading
its images (harness.evaluate.vision measures this). Zeroing a sample's whole proprioception with
probability p in training makes the shortcut stop paying for that share of the batch; evaluation
always sees it. `proprio_dropout` keeps p fixed; `proprio_mask` is the H3DP paper's p-masking
(Appendix D.3, used there for its real-world tasks), p = 1 - t/T over training, from always masked
to never, so the image encoder learns before the shortcut opens.
"""

from __future__ import annotations

import math

import torch


def check_dropout(p: float) -> None:
    if not (math.isfinite(p) and 0.0 <= p < 1.0):
        raise ValueError(f"proprio_dropout must be in [0, 1), got {p}")


def mask_proprio(proprio: torch.Tensor, *, dropout: float, scheduled: bool, progress: float,
                 training: bool) -> torch.Tensor:
    """Both levers: p-masking at training progress `progress` in [0, 1] when `scheduled`, then dropout."""
    if scheduled:
        proprio = drop_proprio(proprio, 1.0 - progress, training)
    return drop_proprio(proprio, dropout, training)


def drop_proprio(proprio: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """(B, ...) normalised proprioception with each sample's zeroed with probability p (training only)."""
    if not training or p == 0.0:
        return proprio
    keep = torch.rand(proprio.shape[0], *([1] * (proprio.dim() - 1)), device=proprio.device) >= p
    return proprio * keep
