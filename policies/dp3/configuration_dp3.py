from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DP3Config:
    segmentation: str = "ideal"  # ideal | no_ideal: which crop of the suite's point clouds to read
    point_widths: tuple[int, ...] = (64, 128, 256)  # per-point MLP, 3 -> 64 -> 128 -> 256, LayerNorm + ReLU
    feature_dim: int = 64  # max-pooled feature projected to this size
    state_widths: tuple[int, ...] = (64, 64)  # DP3's state_mlp_size: Linear(in, 64), ReLU, Linear(64, 64)
    use_proprio: bool = True
    down_dims: tuple[int, ...] = (64, 128)
    step_embed_dim: int = 64
    kernel_size: int = 3

    def __post_init__(self):
        if self.segmentation not in ("ideal", "no_ideal"):
            raise ValueError(f"segmentation must be ideal or no_ideal, got {self.segmentation!r}")
