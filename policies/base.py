"""The interface every policy implements. Policies are pure models: they see tensors, never
simulators or files; the harness builds them from a config dataclass (its options checked against
the dataclass fields) and a `PolicyContext`."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from policies.common.diffusion import DiffusionConfig


@dataclass(frozen=True)
class PolicyContext:
    """What the data and the budget fix for every policy."""

    action_dim: int
    proprio_dim: int
    image_size: tuple[int, int]  # (height, width) of stored frames
    obs_horizon: int  # T_o
    action_horizon: int  # T_a
    pred_horizon: int  # T_p
    depth_range_m: tuple[float, float]  # workspace depth range of the suite
    diffusion: DiffusionConfig


@dataclass(frozen=True)
class DataRequest:
    """What a policy needs from its demo store before training, besides its training windows."""

    # Low-dimensional keys whose per-dimension min/max/mean/std `fit_normalizer` receives.
    stats_keys: tuple[str, ...] = ("action", "proprio")
    # Image keys of which `fit_normalizer` receives a random sample of pixel values under "sample"
    # (data-driven depth layerings such as H3DP's GMM variant).
    pixel_sample_keys: tuple[str, ...] = ()


class Policy(nn.Module, abc.ABC):
    config_class: ClassVar[type]
    # Parameters the EMA copy takes from the live model instead of averaging (e.g. VQ codebooks,
    # whose restarted codes an average would blur into vectors no feature maps to).
    ema_excluded: ClassVar[tuple[str, ...]] = ()
    # Policies trained in consecutive phases name them in order (CARP: tokenizer, then policy); the
    # budget's `train.phases` gives each one's epochs. Empty: one phase.
    training_phases: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config, context: PolicyContext):
        super().__init__()
        self.config = config
        self.context = context
        self.training_progress = 0.0  # step / total steps, set by the trainer (for schedules)

    @property
    def data_request(self) -> DataRequest:
        return DataRequest()

    @property
    @abc.abstractmethod
    def obs_keys(self) -> tuple[str, ...]:
        """Observation keys the policy reads (subset of rgb, depth, proprio, point_cloud...)."""

    @property
    def visual_keys(self) -> tuple[str, ...]:
        """The observation keys of its visual input (images, depth, point clouds): every key it reads
        but proprioception. Empty for a blind policy. Vision reliance shuffles these across windows."""
        return tuple(key for key in self.obs_keys if key != "proprio")

    def visual_features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """The visual part of the policy's condition, one vector per sample (B, D), in eval mode;
        None for a policy without visual input. Its spread across frames tells a collapsed encoder
        (the same vector for every frame) from one that sees."""
        return None

    def denoising_stage(self, steps: torch.Tensor) -> torch.Tensor | None:
        """The 0-based stage of each training timestep for a policy whose condition changes along the
        reverse process (H3DP's scales); None for one condition throughout."""
        return None

    def staged_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss with every timestep conditioned as the reverse process conditions it at
        inference (H3DP: stage k on f̂_k, whatever `train_condition` trains on); for a policy with one
        condition throughout, the training loss itself. Vision reliance per stage is measured on it."""
        return self.compute_loss(batch)

    @abc.abstractmethod
    def fit_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        """Set normalisation from dataset statistics (before training; saved in the state dict)."""

    @abc.abstractmethod
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """batch: obs keys (B, T_o, ...) and action (B, T_p, A) -> (loss, metrics to log)."""

    @abc.abstractmethod
    def predict_action(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """obs keys (B, T_o, ...) -> actions (B, T_p, A) in environment units."""

    def set_phase(self, phase: str) -> None:  # noqa: B027 - single-phase policies ignore it
        """Called by the trainer when a training phase starts (and on resume)."""

    def phase_parameters(self, phase: str):
        """The parameters a phase optimises (default: all of them)."""
        return self.parameters()

    def provenance(self) -> dict[str, Any]:
        """Facts about the policy's origin a run record must keep (e.g. where pretrained weights came
        from, or that they were explicitly left random)."""
        return {}

    def set_training_progress(self, fraction: float) -> None:
        """Called by the trainer before each step with step / total_steps (e.g. for schedules)."""
        self.training_progress = float(fraction)

    def reset(self) -> None:  # noqa: B027 - stateless by default
        """Called at the start of every evaluation episode."""
