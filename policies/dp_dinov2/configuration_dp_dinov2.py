"""Diffusion Policy with a DINOv2 ViT-S/14 image encoder (the paper's Appendix E.4 baseline)."""
from __future__ import annotations

from dataclasses import dataclass

from policies.dp.configuration_dp import DPConfig


@dataclass(frozen=True)
class DPDinoV2Config(DPConfig):
    encoder: str = "dinov2_vits14"
    # Pretrained weights: `auto` (a local file named by $H3DP_DINOV2_WEIGHTS, else the Hugging Face
    # or torch hub cache), a file path (.safetensors, .pth or .bin), or `random`: train from random
    # initialisation, which the run record and the report then state.
    weights: str = "auto"
    # The ViT's input side: cropped images are resized to it (a multiple of the 14-pixel patch).
    input_size: int = 224
    freeze_encoder: bool = False  # train only the projection of the CLS token (and the U-Net)

    def __post_init__(self):
        super().__post_init__()
        if self.encoder != "dinov2_vits14":
            raise ValueError(f"dp_dinov2 uses the dinov2_vits14 encoder, got {self.encoder!r}")
        if self.input_size % 14 or self.input_size < 14:
            raise ValueError(f"input_size must be a positive multiple of the patch size 14, got {self.input_size}")
        if self.use_depth:
            raise ValueError("dp_dinov2 reads RGB only (DINOv2 is an RGB model)")
        if self.visual_norm:
            raise ValueError("dp_dinov2's CLS-token head is its own; visual_norm is a lever of the light and ResNet "
                             "encoders")
