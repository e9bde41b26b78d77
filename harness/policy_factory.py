"""Building a registered policy from a run config and the data it trains on."""

from __future__ import annotations

from harness import registry
from harness.budgets import RunConfig
from harness.errors import HarnessError


def policy_context(config: RunConfig, action_dim: int, proprio_dim: int, depth_range_m: tuple[float, float]):
    from policies.base import PolicyContext
    from policies.common.diffusion import DiffusionConfig

    try:
        diffusion = DiffusionConfig(**config.diffusion)
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"budget {config.budget}: bad diffusion settings ({exc})") from exc
    return PolicyContext(action_dim=action_dim, proprio_dim=proprio_dim, image_size=tuple(config.image_size),
                         obs_horizon=config.horizons["obs"], action_horizon=config.horizons["action"],
                         pred_horizon=config.horizons["pred"], depth_range_m=tuple(depth_range_m),
                         diffusion=diffusion)


def context_for_dataset(config: RunConfig, dataset, suite):
    """The PolicyContext of a run: sizes from its demo store, depth range from its suite."""
    return policy_context(config, dataset.arrays["action"].shape[1], dataset.arrays["proprio"].shape[1],
                          suite.config.depth_range_m)


def build_policy(config: RunConfig, context):
    from harness.budgets import base_policy
    from policies.base import build_config

    policy_class = registry.get("policies", base_policy(config.policy))
    try:
        policy_config = build_config(policy_class.config_class, config.policy_options)
        return policy_class(policy_config, context)
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"policy {config.policy!r} (budget {config.budget}): {exc}") from exc
