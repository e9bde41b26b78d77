"""Diffusion Policy: an image encoder per observation step, features and proprioception
concatenated over T_o into one FiLM condition, and a 1-D temporal U-Net denoising the T_p-step
action chunk. ``DiffusionPolicyDepth`` feeds depth as a fourth channel, the paper's
"Diffusion Policy (w/ depth)" baseline."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from policies.base import Policy, PolicyContext
from policies.common import diffusion
from policies.common.normalizer import Normalizer
from policies.common.unet1d import ConditionalUnet1D
from policies.common.vision import crop, depth_to_unit, make_encoder
from policies.dp.configuration_dp import DPConfig


def images_to_tensor(obs: dict[str, torch.Tensor], use_depth: bool, depth_range: tuple[float, float]) -> torch.Tensor:
    """(B, T, H, W, 3) uint8 rgb [+ (B, T, H, W) metric depth] -> (B*T, C, H, W) floats in [0, 1]."""
    rgb = obs["rgb"]
    images = rgb.flatten(0, 1).permute(0, 3, 1, 2).float() / 255.0
    if use_depth:
        depth = depth_to_unit(obs["depth"].flatten(0, 1).float(), depth_range).unsqueeze(1)
        images = torch.cat([images, depth], dim=1)
    return images


class DiffusionPolicy(Policy):
    """Diffusion Policy on RGB (Chi et al. 2023)."""

    config_class = DPConfig

    def __init__(self, config: DPConfig, context: PolicyContext):
        super().__init__(config, context)
        h, w = context.image_size
        self.crop_size = (int(round(h * config.crop_fraction)), int(round(w * config.crop_fraction)))
        self.encoder = make_encoder(config.encoder, 4 if config.use_depth else 3, config.feature_dim,
                                    config.encoder_channels)
        proprio = context.proprio_dim if config.use_proprio else 0
        cond_dim = context.obs_horizon * (config.feature_dim + proprio)
        self.unet = ConditionalUnet1D(context.action_dim, cond_dim, config.down_dims, config.step_embed_dim,
                                      config.kernel_size)
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim})
        self.scheduler = diffusion.make_scheduler(context.diffusion)

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return ("rgb", "depth", "proprio") if self.config.use_depth else ("rgb", "proprio")

    def fit_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        self.normalizer.fit(stats)

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Observation window -> one condition vector per sample (B, cond_dim)."""
        batch = obs["rgb"].shape[0]
        images = images_to_tensor(obs, self.config.use_depth, self.context.depth_range_m)
        features = self.encoder(crop(images, self.crop_size, random=self.training)).view(batch, -1)
        if self.config.use_proprio:
            proprio = self.normalizer.normalize("proprio", obs["proprio"].float()).flatten(1)
            features = torch.cat([features, proprio], dim=-1)
        return features

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        cond = self.encode(batch)
        actions = self.normalizer.normalize("action", batch["action"].float())
        loss = diffusion.diffusion_loss(lambda a, t: self.unet(a, t, cond), actions, self.scheduler,
                                        self.context.diffusion.prediction_type)
        return loss, {"loss": float(loss.detach())}

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        cond = self.encode(obs)
        shape = (cond.shape[0], self.context.pred_horizon, self.context.action_dim)
        actions = diffusion.sample(lambda a, t: self.unet(a, t, cond), shape, self.scheduler,
                                   self.context.diffusion.inference_timesteps, device=cond.device)
        return self.normalizer.unnormalize("action", actions)


class DiffusionPolicyDepth(DiffusionPolicy):
    """Diffusion Policy on RGB-D as a 4-channel image (the paper's DP w/ depth)."""

    def __init__(self, config: DPConfig, context: PolicyContext):
        super().__init__(dataclasses.replace(config, use_depth=True), context)


