"""Building a registered policy from a run config: the one place a `PolicyContext` is made."""

from __future__ import annotations

from harness import registry
from harness.budgets import RunConfig, base_policy
from harness.errors import HarnessError
from harness.schema import from_mapping
from harness.suites.base import SuiteConfig


def policy_context(config: RunConfig, suite_config: SuiteConfig, action_dim: int, proprio_dim: int):
    """What the data and the budget fix for every policy: sizes of the data, the budget's horizons,
    image size and diffusion settings, and the suite's depth range."""
    from policies.base import PolicyContext
    from policies.common.diffusion import DiffusionConfig

    diffusion = from_mapping(DiffusionConfig, config.diffusion, f"budget {config.budget}: diffusion")
    spec = config.horizons
    return PolicyContext(action_dim=action_dim, proprio_dim=proprio_dim, image_size=tuple(config.image_size),
                         obs_horizon=spec.obs_horizon, action_horizon=spec.action_horizon,
                         pred_horizon=spec.pred_horizon, depth_range_m=suite_config.depth_range_for(config.camera),
                         diffusion=diffusion)


def policy_context_for(config: RunConfig, suite, dataset):
    """The PolicyContext of a run: action and proprio sizes from its demo store."""
    return policy_context(config, suite.config, dataset.arrays["action"].shape[1], dataset.arrays["proprio"].shape[1])


def policy_config(config: RunConfig):
    """The policy's typed config from the run's options (checked, so a bad option fails before any
    work starts)."""
    policy_class = registry.get("policies", base_policy(config.policy))
    return from_mapping(policy_class.config_class, config.policy_options,
                        f"policy {config.policy!r} (budget {config.budget}) options")


def build_policy(config: RunConfig, context):
    policy_class = registry.get("policies", base_policy(config.policy))
    policy_config_ = policy_config(config)
    try:
        return policy_class(policy_config_, context)
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"policy {config.policy!r} (budget {config.budget}): {exc}") from exc


def policy_source_files(policy: str) -> tuple[str, ...]:
    """The files of this checkout a policy (or ablation variant) runs, found from its entry point's
    module without importing it; empty for a policy from outside the repository or an unknown name."""
    from harness import provenance

    module = registry.module_of("policies", base_policy(policy))
    return provenance.source_files(module) if module else ()


def policy_source_hash(policy: str) -> str | None:
    """The hash of a policy's source files in this checkout; None for a policy from outside it."""
    from harness import provenance

    files = policy_source_files(policy)
    return provenance.source_hash(files) if files else None
