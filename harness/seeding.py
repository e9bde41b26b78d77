"""Episode seeds. Demonstration and evaluation episodes draw from disjoint integer ranges, so no
evaluation layout is ever a training layout, and every episode's seed is recorded with it."""

from __future__ import annotations

from harness.errors import HarnessError

EPISODES_PER_SEED = 100_000
MAX_SEED = 9_999
DEMO_SEED_BASE = 0  # demo episode seeds lie in [0, 1e9)
EVAL_SEED_BASE = 1_000_000_000  # evaluation episode seeds lie in [1e9, 2e9)


def _check(seed: int, index: int) -> None:
    if not 0 <= seed <= MAX_SEED:
        raise HarnessError(f"seed must be in [0, {MAX_SEED}], got {seed}")
    if not 0 <= index < EPISODES_PER_SEED:
        raise HarnessError(f"episode index must be in [0, {EPISODES_PER_SEED}), got {index}")


def demo_episode_seed(seed: int, index: int) -> int:
    _check(seed, index)
    return DEMO_SEED_BASE + seed * EPISODES_PER_SEED + index


def eval_episode_seed(seed: int, index: int) -> int:
    _check(seed, index)
    return EVAL_SEED_BASE + seed * EPISODES_PER_SEED + index
