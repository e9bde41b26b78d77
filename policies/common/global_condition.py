"""The training and sampling every "one condition vector per sample" diffusion policy shares.

A subclass builds `self.unet`, `self.normalizer` and `self.scheduler` and implements `encode(obs)`
-> (B, cond_dim); this class adds the diffusion loss and the reverse process around it. DP, DP (w/
depth) and DP3 are such policies; H3DP is not (its condition changes with the denoising stage).
"""

from __future__ import annotations

import abc

import numpy as np
import torch

from policies.base import Policy
from policies.common import diffusion


class GlobalConditionDiffusionPolicy(Policy):
    @abc.abstractmethod
    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Observation window -> one FiLM condition vector per sample (B, cond_dim)."""

    def fit_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        self.normalizer.fit(stats)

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
