from __future__ import annotations

from dataclasses import dataclass

from policies.common.proprio import check_dropout


@dataclass(frozen=True)
class DPConfig:
    encoder: str = "light"  # light | resnet18
    feature_dim: int = 64  # per image, per observation step
    encoder_channels: tuple[int, ...] = (16, 32, 64, 64)  # light encoder only
    crop_fraction: float = 0.9  # random crop in training, centre crop in evaluation (1.0 = none)
    use_depth: bool = False  # DP (w/ depth): depth as a 4th image channel
    use_proprio: bool = True
    # False: no image input at all (the blind control `dp-blind`: proprioception only, the same U-Net,
    # horizons and training), whose vision reliance is 0 by construction.
    use_vision: bool = True
    # Levers against the proprioceptive shortcut (off in every budget; docs/design-choices.md, "Vision
    # reliance"): a LayerNorm on the image features, as DP3's encoder ends in, so the FiLM condition
    # sees them at the scale of the normalised proprioception; proprioception dropped per sample
    # with this probability in training; and the H3DP paper's p-masking (Appendix D.3: dropped with
    # p = 1 - t/T), H3DP's `proprio_mask`, here for DP alike.
    visual_norm: bool = False
    proprio_dropout: float = 0.0
    proprio_mask: bool = False
    down_dims: tuple[int, ...] = (64, 128)
    step_embed_dim: int = 64
    kernel_size: int = 3

    def __post_init__(self):
        if not (self.use_vision or self.use_proprio):
            raise ValueError("a policy needs an input: use_vision and use_proprio cannot both be false")
        check_dropout(self.proprio_dropout)
        if self.proprio_mask and not (self.use_vision and self.use_proprio):
            raise ValueError("proprio_mask masks proprioception so that the images are read: it needs both inputs")
