"""DP3: a PointNet-style encoder (shared per-point MLP with LayerNorm, max-pool, projection) and a
state MLP give the FiLM condition of the shared 1-D U-Net. DP3's own diffusion settings (sample
prediction, DDIM with 10 steps) are set by the budget (`policy_diffusion.dp3`).

As in DP3's code, the point clouds are min-max normalised to [-1, 1] per coordinate (its
LinearNormalizer fits `point_cloud` in "limits" mode over every point of every frame) before the
encoder sees them, like the actions and the state."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from policies.base import DataRequest, PolicyContext
from policies.common import diffusion
from policies.common.global_condition import GlobalConditionDiffusionPolicy
from policies.common.normalizer import Normalizer
from policies.common.unet1d import ConditionalUnet1D
from policies.dp3.configuration_dp3 import DP3Config


def mlp(widths: tuple[int, ...], in_dim: int, norm: bool) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(in_dim, width), *([nn.LayerNorm(width)] if norm else []), nn.ReLU()]
        in_dim = width
    return layers


def state_mlp(in_dim: int, widths: tuple[int, ...]) -> nn.Sequential:
    """DP3's state MLP (its create_mlp with state_mlp_size): Linear-ReLU between the widths and a
    last Linear with no activation, e.g. (64, 64): Linear(in, 64), ReLU, Linear(64, 64)."""
    return nn.Sequential(*mlp(widths[:-1], in_dim, norm=False),
                         nn.Linear(widths[-2] if len(widths) > 1 else in_dim, widths[-1]))


class PointNetEncoder(nn.Module):
    def __init__(self, widths: tuple[int, ...], feature_dim: int):
        super().__init__()
        self.point_mlp = nn.Sequential(*mlp(widths, 3, norm=True))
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
            self.state_mlp = state_mlp(context.proprio_dim, tuple(config.state_widths))
            state_dim = config.state_widths[-1]
        cond_dim = context.obs_horizon * (config.feature_dim + state_dim)
        self.unet = ConditionalUnet1D(context.action_dim, cond_dim, tuple(config.down_dims), config.step_embed_dim,
                                      config.kernel_size)
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim,
                                      self.points_key: 3})
        self.scheduler = diffusion.make_scheduler(context.diffusion)

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return (self.points_key, "proprio") if self.config.use_proprio else (self.points_key,)

    @property
    def data_request(self) -> DataRequest:
        # Per-coordinate limits of the clouds (x, y, z over every point of every frame), as DP3 fits them.
        return DataRequest(stats_keys=("action", "proprio", self.points_key))

    def fit_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        # Training gets the clouds' limits through data_request; callers that only time an untrained
        # policy (`harness bench inference`) pass unit limits for actions and state, and the clouds
        # then keep unit limits too (the identity).
        unit = {"min": -np.ones(3), "max": np.ones(3)}
        super().fit_normalizer({self.points_key: unit, **stats})

    def visual_features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        points = self.normalizer.normalize(self.points_key, obs[self.points_key].float())
        return self.encoder(points.flatten(0, 1)).view(points.shape[0], -1)

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        features = self.visual_features(obs)
        if self.config.use_proprio:
            state = self.normalizer.normalize("proprio", obs["proprio"].float())
            features = torch.cat([features, self.state_mlp(state).flatten(1)], dim=-1)
        return features
