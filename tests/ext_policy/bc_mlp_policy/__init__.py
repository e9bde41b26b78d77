"""Behaviour cloning with an MLP: downsampled RGB and proprioception -> the T_p-step action chunk."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from policies.base import Policy, PolicyContext
from policies.common.normalizer import Normalizer


@dataclass(frozen=True)
class BCMLPConfig:
    image_pool: int = 8  # RGB is average-pooled to (H/pool, W/pool)
    hidden: int = 256


class BCMLPPolicy(Policy):
    """Behaviour cloning MLP (example outside package)."""

    config_class = BCMLPConfig

    def __init__(self, config: BCMLPConfig, context: PolicyContext):
        super().__init__(config, context)
        h, w = context.image_size
        pixels = 3 * (h // config.image_pool) * (w // config.image_pool)
        inputs = context.obs_horizon * (pixels + context.proprio_dim)
        self.mlp = nn.Sequential(nn.Linear(inputs, config.hidden), nn.ReLU(), nn.Linear(config.hidden, config.hidden),
                                 nn.ReLU(), nn.Linear(config.hidden, context.pred_horizon * context.action_dim))
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim})

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return ("rgb", "proprio")

    def fit_normalizer(self, stats) -> None:
        self.normalizer.fit(stats)

    def _forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        batch = obs["rgb"].shape[0]
        images = obs["rgb"].flatten(0, 1).permute(0, 3, 1, 2).float() / 255.0
        pooled = F.avg_pool2d(images, self.config.image_pool).reshape(batch, -1)
        proprio = self.normalizer.normalize("proprio", obs["proprio"].float()).flatten(1)
        out = self.mlp(torch.cat([pooled, proprio], dim=-1))
        return out.view(batch, self.context.pred_horizon, self.context.action_dim)

    def compute_loss(self, batch):
        loss = F.mse_loss(self._forward(batch), self.normalizer.normalize("action", batch["action"].float()))
        return loss, {"loss": float(loss.detach())}

    @torch.no_grad()
    def predict_action(self, obs):
        return self.normalizer.unnormalize("action", self._forward(obs))
