"""Depth-aware layering (Section 3.1): each pixel goes to a depth layer, and the RGB-D image is
split into N+1 masked images, one per layer.

Linear-increasing discretisation (Eq. 1, after MonoDETR):
    m = floor(-0.5 + 0.5 * sqrt(1 + 4 (N+1)(N+2) (d - d_min) / (d_max - d_min + eps)))
Bins widen linearly with depth, so near depths (the robot's workspace) get the finest layers. For
N = 3 the layer boundaries in normalised depth are 0.1, 0.3 and 0.6; layer N holds [0.6, 1].

Pixels nearer than d_min go to layer 0, farther than d_max to layer N, and pixels with no depth
return (0) to layer N: with no geometry they are background.
"""

from __future__ import annotations

import numpy as np
import torch


def depth_layer_index(depth: torch.Tensor, n_layers: int, d_min: float | torch.Tensor, d_max: float | torch.Tensor,
                      eps: float = 1e-6) -> torch.Tensor:
    """Layer index in 0..N of every pixel (Eq. 1), as int64 of depth's shape."""
    normalised = ((depth - d_min) / (d_max - d_min + eps)).clamp(0.0, 1.0)
    scale = 4.0 * (n_layers + 1) * (n_layers + 2)
    index = torch.floor(-0.5 + 0.5 * torch.sqrt(1.0 + scale * normalised)).long().clamp(0, n_layers)
    return torch.where(depth > 0, index, torch.full_like(index, n_layers))


def lid_boundaries(n_layers: int) -> np.ndarray:
    """Normalised depths where Eq. 1 steps to the next layer: m(m+1) / ((N+1)(N+2)) for m = 1..N."""
    m = np.arange(1, n_layers + 1)
    return m * (m + 1) / ((n_layers + 1) * (n_layers + 2))


def gmm_layer_table(depth_sample: np.ndarray, n_layers: int, d_min: float, d_max: float, grid: int = 2048,
                    seed: int = 0) -> np.ndarray:
    """GMM layering (Appendix E.3): fit N+1 Gaussians to the dataset's depths and tabulate, over a
    grid on [d_min, d_max], the rank (by mean depth) of the most likely component."""
    from sklearn.mixture import GaussianMixture

    values = depth_sample[(depth_sample > 0)].reshape(-1, 1).astype(np.float64)
    gmm = GaussianMixture(n_components=n_layers + 1, random_state=seed).fit(values)
    rank = np.argsort(np.argsort(gmm.means_.ravel()))
    points = np.linspace(d_min, d_max, grid).reshape(-1, 1)
    return rank[gmm.predict(points)].astype(np.int64)


def gmm_layer_index(depth: torch.Tensor, table: torch.Tensor, d_min: float, d_max: float) -> torch.Tensor:
    position = ((depth - d_min) / (d_max - d_min)).clamp(0.0, 1.0) * (len(table) - 1)
    index = table[position.round().long()]
    return torch.where(depth > 0, index, torch.full_like(index, int(table.max())))


def partition(rgbd: torch.Tensor, layer_index: torch.Tensor, n_layers: int) -> torch.Tensor:
    """(B, C, H, W) image and (B, H, W) layer index -> (B, N+1, C, H, W): layer m keeps its own
    pixels and zeros the rest, so the N+1 masks partition the image."""
    masks = layer_index.unsqueeze(1) == torch.arange(n_layers + 1, device=rgbd.device).view(1, -1, 1, 1)
    return rgbd.unsqueeze(1) * masks.unsqueeze(2).to(rgbd.dtype)
