"""H3DP policy: layered RGB-D -> multi-scale features {f̂_k} -> coarse-to-fine denoising.

How f̂_k enters the U-Net (the paper does not say; docs/design-choices.md): one projection, shared by
all scales, maps f̂_k (N layers x C x h_K x w_K) to a vector per observation step; concatenated over
T_o with proprioception it is the U-Net's FiLM condition, exactly where Diffusion Policy puts its
image features. Sharing the projection keeps every f̂_k in the one space the denoiser was trained on.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from policies.base import DataRequest, Policy, PolicyContext
from policies.common import diffusion
from policies.common.multiscale_vq import MultiScaleQuantizer
from policies.common.normalizer import Normalizer
from policies.common.proprio import mask_proprio
from policies.common.unet1d import ConditionalUnet1D
from policies.common.vision import crop, crop_shape, depth_to_unit
from policies.h3dp.configuration_h3dp import H3DPConfig
from policies.h3dp.layering import depth_layer_index, gmm_layer_index, gmm_layer_table, partition
from policies.h3dp.multiscale import LayeredEncoder

GMM_GRID = 2048


def stage_index(steps: torch.Tensor, train_timesteps: int, boundaries: tuple[float, ...]) -> torch.Tensor:
    """0-based stage k-1 of each (0-based) diffusion timestep.

    The paper assigns t in (tau_{k-1}, tau_k] to f̂_k and wants coarse features on the earliest, noisiest
    denoising steps; we read its boundaries along the denoising direction: with t' = t + 1 in 1..T,
    stage k holds t' in (T (1 - tau_k), T (1 - tau_{k-1})]. For T = 50 and {0, .4, .6, .8, 1}:
    t' in 31..50 -> f̂_1 (1x1), 21..30 -> f̂_2, 11..20 -> f̂_3, 1..10 -> f̂_4 (finest).
    """
    t = (steps + 1).double()
    stage = torch.zeros_like(steps)
    for tau in boundaries[1:-1]:
        stage += (t <= train_timesteps * (1.0 - tau) + 1e-6).long()
    return stage


class H3DPPolicy(Policy):
    """H3DP: depth-aware layering, multi-scale representation, hierarchical action generation."""

    config_class = H3DPConfig
    ema_excluded = ("quantizer.codebooks",)

    def __init__(self, config: H3DPConfig, context: PolicyContext):
        super().__init__(config, context)
        self.crop_size = crop_shape(context.image_size, config.crop_fraction)
        layers = config.encoded_layers
        finest = tuple(config.active_scales[-1])
        self.encoder = LayeredEncoder(layers, 4, tuple(config.encoder_widths), config.channels, finest)
        self.quantizer = MultiScaleQuantizer(layers, config.channels, config.codebook_size, config.active_scales,
                                             config.beta, quantize=config.vector_quantize)
        reduced = 8
        self.projection = nn.Sequential(
            nn.Conv2d(layers * config.channels, layers * reduced, 1, groups=layers), nn.Flatten(),
            nn.Linear(layers * reduced * finest[0] * finest[1], config.cond_dim), nn.Mish(),
            *([nn.LayerNorm(config.cond_dim)] if config.visual_norm else []))
        proprio = context.proprio_dim if config.use_proprio else 0
        self.unet = ConditionalUnet1D(context.action_dim, context.obs_horizon * (config.cond_dim + proprio),
                                      tuple(config.down_dims), config.step_embed_dim, config.kernel_size)
        self.normalizer = Normalizer({"action": context.action_dim, "proprio": context.proprio_dim})
        self.register_buffer("gmm_table", torch.zeros(GMM_GRID, dtype=torch.long))
        self.scheduler = diffusion.make_scheduler(context.diffusion)

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return ("rgb", "depth", "proprio")

    @property
    def data_request(self) -> DataRequest:
        # The GMM layering fits its bands to the depth pixels of the demos.
        return DataRequest(pixel_sample_keys=("depth",) if self.config.layering == "gmm" else ())

    def visual_parameters(self) -> int:
        """Parameters of the visual encoder (encoders, codebooks, refiners), the paper's < 0.7M."""
        return sum(p.numel() for m in (self.encoder, self.quantizer) for p in m.parameters())

    def fit_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        self.normalizer.fit(stats)
        if self.config.layering == "gmm":
            d_min, d_max = self.context.depth_range_m
            table = gmm_layer_table(stats["depth"]["sample"], self.config.n_layers, d_min, d_max, GMM_GRID)
            self.gmm_table.copy_(torch.from_numpy(table))

    # --- Section 3.1: depth-aware layering ---------------------------------------------------------
    def layer_images(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] and (B, H, W) metres -> encoded layer images (B, M, 4, H, W)."""
        config = self.config
        rgbd = torch.cat([rgb, depth_to_unit(depth, self.context.depth_range_m).unsqueeze(1)], dim=1)
        if config.layering == "none":
            return rgbd.unsqueeze(1)
        d_min, d_max = self.context.depth_range_m
        if config.depth_range == "per_frame":
            valid = depth > 0
            big = torch.finfo(depth.dtype).max
            d_min = torch.where(valid, depth, big).flatten(1).min(1).values.view(-1, 1, 1)
            d_max = torch.where(valid, depth, -big).flatten(1).max(1).values.view(-1, 1, 1)
        if config.layering == "lid":
            index = depth_layer_index(depth, config.n_layers, d_min, d_max, config.eps)
        else:
            index = gmm_layer_index(depth, self.gmm_table, *self.context.depth_range_m)
        return partition(rgbd, index, config.n_layers)[:, :config.encoded_layers]

    # --- Section 3.2: multi-scale representation ---------------------------------------------------
    def encode(self, obs: dict[str, torch.Tensor]) -> tuple[list[torch.Tensor], torch.Tensor, dict[str, float]]:
        """Observation window -> one FiLM condition per scale [(B, cond)]*K, L_consistency, usage."""
        b = obs["rgb"].shape[0]
        multiscale, consistency, usage = self._multiscale(obs)
        proprio = None
        if self.config.use_proprio:
            proprio = mask_proprio(self.normalizer.normalize("proprio", obs["proprio"].float()).flatten(1),
                                   dropout=self.config.proprio_dropout, scheduled=self.config.proprio_mask,
                                   progress=self.training_progress, training=self.training)
        conds = [self._project(f_hat, b) for f_hat in multiscale]
        return [c if proprio is None else torch.cat([c, proprio], dim=-1) for c in conds], consistency, usage

    def _multiscale(self, obs: dict[str, torch.Tensor]) -> tuple[list[torch.Tensor], torch.Tensor, dict[str, float]]:
        """Observation window -> f̂_1 .. f̂_K of every frame (B*T_o, M, C, h_K, w_K), L_consistency, usage."""
        rgb = obs["rgb"].flatten(0, 1).permute(0, 3, 1, 2).float() / 255.0
        depth = obs["depth"].flatten(0, 1).float().unsqueeze(1)
        rgbd = crop(torch.cat([rgb, depth], dim=1), self.crop_size, random=self.training)
        features = self.encoder(self.layer_images(rgbd[:, :3], rgbd[:, 3]))
        multiscale, consistency, usage, _ = self.quantizer(features)
        return multiscale, consistency, usage

    def _project(self, f_hat: torch.Tensor, batch: int) -> torch.Tensor:
        """One scale's f̂_k of every frame -> its visual condition, T_o steps concatenated (B, T_o * cond_dim)."""
        return self.projection(f_hat.flatten(1, 2)).view(batch, -1)

    def visual_features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """The finest scale's projected f̂_K: what training conditions on (Eq. 5) and the last
        denoising stage acts on."""
        return self._project(self._multiscale(obs)[0][-1], obs["rgb"].shape[0])

    # --- Section 3.3: hierarchical action generation -----------------------------------------------
    def denoising_stage(self, steps: torch.Tensor) -> torch.Tensor | None:
        if len(self.config.active_scales) == 1 or not self.config.hierarchical_action:
            return None  # one condition, f̂_K, along the whole reverse process
        return self._stage(steps, len(self.config.active_scales))

    def _stage(self, steps: torch.Tensor, n_scales: int) -> torch.Tensor:
        if n_scales == 1 or not self.config.hierarchical_action:
            return torch.full_like(steps, n_scales - 1)
        return stage_index(steps, self.context.diffusion.train_timesteps, self.config.stage_boundaries)

    def _denoiser(self, conds: list[torch.Tensor], per_stage: bool):
        stacked = torch.stack(conds)  # (K, B, cond)

        def denoise(actions: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
            stage = self._stage(steps, len(conds)) if per_stage else torch.full_like(steps, len(conds) - 1)
            return self.unet(actions, steps, stacked[stage, torch.arange(len(steps))])

        return denoise

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        return self._loss(batch, per_stage=self.config.train_condition == "stage")

    def staged_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        return self._loss(batch, per_stage=True)

    def _loss(self, batch: dict[str, torch.Tensor], per_stage: bool) -> tuple[torch.Tensor, dict[str, float]]:
        conds, consistency, usage = self.encode(batch)
        actions = self.normalizer.normalize("action", batch["action"].float())
        denoise = self._denoiser(conds, per_stage=per_stage)
        diffusion_loss = diffusion.diffusion_loss(denoise, actions, self.scheduler,
                                                  self.context.diffusion.prediction_type)
        loss = diffusion_loss + self.config.alpha * consistency
        return loss, {"loss": float(loss.detach()), "diffusion_loss": float(diffusion_loss.detach()),
                      "consistency_loss": float(consistency.detach()), **usage}

    @torch.no_grad()
    def predict_action(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        conds, _, _ = self.encode(obs)
        shape = (conds[0].shape[0], self.context.pred_horizon, self.context.action_dim)
        actions = diffusion.sample(self._denoiser(conds, per_stage=True), shape, self.scheduler,
                                   self.context.diffusion.inference_timesteps, device=conds[0].device)
        return self.normalizer.unnormalize("action", actions)
