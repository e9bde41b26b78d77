"""Diffusion Policy: an image encoder per observation step, features and proprioception
concatenated over T_o into one FiLM condition, and a 1-D temporal U-Net denoising the T_p-step
action chunk. ``DiffusionPolicyDepth`` feeds depth as a fourth channel, the paper's
"Diffusion Policy (w/ depth)" baseline."""

from __future__ import annotations

import dataclasses

import torch

from policies.base import PolicyContext
from policies.common import diffusion
from policies.common.global_condition import GlobalConditionDiffusionPolicy
from policies.common.normalizer import Normalizer
from policies.common.proprio import mask_proprio
from policies.common.unet1d import ConditionalUnet1D
from policies.common.vision import crop, crop_shape, depth_to_unit, make_encoder
from policies.dp.configuration_dp import DPConfig


def images_to_tensor(obs: dict[str, torch.Tensor], use_depth: bool, depth_range: tuple[float, float]) -> torch.Tensor:
    """(B, T, H, W, 3) uint8 rgb [+ (B, T, H, W) metric depth] -> (B*T, C, H, W) floats in [0, 1]."""
    rgb = obs["rgb"]
    images = rgb.flatten(0, 1).permute(0, 3, 1, 2).float() / 255.0
    if use_depth:
        depth = depth_to_unit(obs["depth"].flatten(0, 1).float(), depth_range).unsqueeze(1)
        images = torch.cat([images, depth], dim=1)
    return images


def image_features(obs: dict[str, torch.Tensor], encoder: torch.nn.Module, crop_size: tuple[int, int],
                   training: bool, use_depth: bool, depth_range: tuple[float, float]) -> torch.Tensor:
    """Observation window -> the image features of every step, one vector per sample (B, T_o * feature_dim)."""
    images = images_to_tensor(obs, use_depth, depth_range)
    return encoder(crop(images, crop_size, random=training)).view(obs["rgb"].shape[0], -1)


def encode_observation(obs: dict[str, torch.Tensor], encoder: torch.nn.Module | None, crop_size: tuple[int, int],
                       training: bool, normalizer: Normalizer, use_depth: bool, use_proprio: bool,
                       depth_range: tuple[float, float], proprio_dropout: float = 0.0, proprio_mask: bool = False,
                       progress: float = 0.0) -> torch.Tensor:
    """Observation window -> image features of every step (none without an encoder) [then normalised
    proprioception of every step, masked per sample in training by `proprio_mask`'s schedule at
    training `progress` and by `proprio_dropout`], one vector per sample (B, T_o * ([feature_dim] + [proprio_dim]))."""
    parts = []
    if encoder is not None:
        parts.append(image_features(obs, encoder, crop_size, training, use_depth, depth_range))
    if use_proprio:
        proprio = normalizer.normalize("proprio", obs["proprio"].float()).flatten(1)
        parts.append(mask_proprio(proprio, dropout=proprio_dropout, scheduled=proprio_mask, progress=progress,
                                  training=training))
    return torch.cat(parts, dim=-1)


class DiffusionPolicy(GlobalConditionDiffusionPolicy):
    """Diffusion Policy on RGB (Chi et al. 2023)."""

    config_class = DPConfig

    def __init__(self, config: DPConfig, context: PolicyContext):
        super().__init__(config, context)
        self.crop_size = crop_shape(context.image_size, config.crop_fraction)
        self.encoder = self.build_encoder(config) if config.use_vision else None
        proprio = context.proprio_dim if config.use_proprio else 0
        cond_dim = context.obs_horizon * ((config.feature_dim if config.use_vision else 0) + proprio)
        self.unet = ConditionalUnet1D(context.action_dim, cond_dim, config.down_dims, config.step_embed_dim,
                                      config.kernel_size)
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim})
        self.scheduler = diffusion.make_scheduler(context.diffusion)

    def build_encoder(self, config: DPConfig) -> torch.nn.Module:
        """(B*T, C, h, w) images in [0, 1] -> (B*T, feature_dim) [layer-normalised with `visual_norm`]."""
        encoder = make_encoder(config.encoder, 4 if config.use_depth else 3, config.feature_dim,
                               config.encoder_channels)
        return torch.nn.Sequential(encoder, torch.nn.LayerNorm(config.feature_dim)) if config.visual_norm else encoder

    @property
    def obs_keys(self) -> tuple[str, ...]:
        images = (("rgb", "depth") if self.config.use_depth else ("rgb",)) if self.config.use_vision else ()
        return (*images, "proprio")

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Observation window -> one condition vector per sample (B, cond_dim)."""
        return encode_observation(obs, self.encoder, self.crop_size, self.training, self.normalizer,
                                  self.config.use_depth, self.config.use_proprio, self.context.depth_range_m,
                                  self.config.proprio_dropout, self.config.proprio_mask, self.training_progress)

    def visual_features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor | None:
        if self.encoder is None:
            return None
        return image_features(obs, self.encoder, self.crop_size, self.training, self.config.use_depth,
                              self.context.depth_range_m)


class DiffusionPolicyDepth(DiffusionPolicy):
    """Diffusion Policy on RGB-D as a 4-channel image (the paper's DP w/ depth)."""

    def __init__(self, config: DPConfig, context: PolicyContext):
        super().__init__(dataclasses.replace(config, use_depth=True), context)


