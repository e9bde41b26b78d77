from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DPConfig:
    encoder: str = "light"  # light | resnet18
    feature_dim: int = 64  # per image, per observation step
    encoder_channels: tuple[int, ...] = (16, 32, 64, 64)  # light encoder only
    crop_fraction: float = 0.9  # random crop in training, centre crop in evaluation (1.0 = none)
    use_depth: bool = False  # DP (w/ depth): depth as a 4th image channel
    use_proprio: bool = True
    down_dims: tuple[int, ...] = (64, 128)
    step_embed_dim: int = 64
    kernel_size: int = 3
