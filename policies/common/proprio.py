"""Proprioception dropout: a lever against the proprioceptive shortcut.

Given proprioception, an image policy at a small budget can fit its demonstrations without reading
its images (harness.evaluate.vision measures this). Zeroing a sample's whole proprioception with
probability p in training makes the shortcut stop paying for that share of the batch; evaluation
always sees it. H3DP's own schedule (Appendix D.3, `proprio_mask`) is another form of the same idea.
"""

from __future__ import annotations

import math

import torch


def check_dropout(p: float) -> None:
    if not (math.isfinite(p) and 0.0 <= p < 1.0):
        raise ValueError(f"proprio_dropout must be in [0, 1), got {p}")


def drop_proprio(proprio: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """(B, ...) normalised proprioception with each sample's zeroed with probability p (training only)."""
    if not training or p == 0.0:
        return proprio
    keep = torch.rand(proprio.shape[0], *([1] * (proprio.dim() - 1)), device=proprio.device) >= p
    return proprio * keep
