"""DP3: a PointNet-style encoder (shared per-point MLP with LayerNorm, max-pool, projection) and a
state MLP give the FiLM condition of the shared 1-D U-Net. DP3's own diffusion settings (sample
prediction, DDIM with 10 steps) are set by the budget (`policy_diffusion.dp3`)."""

from __future__ import annotations

import torch
from torch import nn

from policies.base import PolicyContext
from policies.common import diffusion
from policies.common.global_condition import GlobalConditionDiffusionPolicy
from policies.common.normalizer import Normalizer
from policies.common.unet1d import ConditionalUnet1D
from policies.dp3.configuration_dp3 import DP3Config


def mlp(widths: tuple[int, ...], in_dim: int, norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(in_dim, width), *([nn.LayerNorm(width)] if norm else []), nn.ReLU()]
        in_dim = width
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    def __init__(self, widths: tuple[int, ...], feature_dim: int):
        super().__init__()
        self.point_mlp = mlp(widths, 3, norm=True)
        self.projection = nn.Sequential(nn.Linear(widths[-1], feature_dim), nn.LayerNorm(feature_dim))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, P, 3) -> (B, feature_dim): order-invariant through the max over points."""
        return self.projection(self.point_mlp(points).max(dim=1).values)


class DP3Policy(GlobalConditionDiffusionPolicy):
    """DP3: 3D Diffusion Policy on cropped point clouds (Ze et al. 2024)."""

    config_class = DP3Config

    def __init__(self, config: DP3Config, context: PolicyContext):
        super().__init__(config, context)
        self.points_key = f"point_cloud_{config.segmentation}"
        self.encoder = PointNetEncoder(tuple(config.point_widths), config.feature_dim)
        state_dim = 0
        if config.use_proprio:
            self.state_mlp = mlp(tuple(config.state_widths), context.proprio_dim, norm=False)
            state_dim = config.state_widths[-1]
        cond_dim = context.obs_horizon * (config.feature_dim + state_dim)
        self.unet = ConditionalUnet1D(context.action_dim, cond_dim, tuple(config.down_dims), config.step_embed_dim,
                                      config.kernel_size)
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim})
        self.scheduler = diffusion.make_scheduler(context.diffusion)

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return (self.points_key, "proprio") if self.config.use_proprio else (self.points_key,)

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        points = obs[self.points_key].float()
        batch = points.shape[0]
        features = self.encoder(points.flatten(0, 1)).view(batch, -1)
        if self.config.use_proprio:
            state = self.normalizer.normalize("proprio", obs["proprio"].float())
            features = torch.cat([features, self.state_mlp(state).flatten(1)], dim=-1)
        return features
