"""Episode seeds. Demonstration and evaluation episodes draw from disjoint integer ranges, so no
evaluation layout is ever a training layout, and every episode's seed is recorded with it. RL experts
train on a third range and are selected on a fourth, so neither touches the layouts they later
demonstrate on or that policies are evaluated on. All of them fit a uint32 (what simulators accept)."""

from __future__ import annotations

from harness.errors import HarnessError

EPISODES_PER_SEED = 100_000
MAX_SEED = 9_999
DEMO_SEED_BASE = 0  # demo episode seeds lie in [0, 1e9)
EVAL_SEED_BASE = 1_000_000_000  # evaluation episode seeds lie in [1e9, 2e9)
RL_TRAINING_SEED_BASE = 2_000_000_000  # an RL expert's training layouts lie in [2e9, 3e9)
RL_SELECTION_SEED_BASE = 3_000_000_000  # the layouts an RL expert is measured and selected on: [3e9, 4e9)
MAX_RL_ENVS = 64  # each training env draws its own block of EPISODES_PER_SEED layouts
MAX_RL_SEED = 1_000_000_000 // (EPISODES_PER_SEED * MAX_RL_ENVS) - 1  # 155: the training range holds them all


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


def rl_training_episode_seed(seed: int, env: int, index: int) -> int:
    """The layout of training episode `index` of env `env` of the RL expert of seed `seed`: experts of
    different seeds, or of one seed with different env counts, share no block."""
    if not 0 <= seed <= MAX_RL_SEED:
        raise HarnessError(f"an RL expert's seed must be in [0, {MAX_RL_SEED}], got {seed}")
    if not 0 <= env < MAX_RL_ENVS:
        raise HarnessError(f"an RL expert trains on at most {MAX_RL_ENVS} envs, got env {env}")
    if not 0 <= index < EPISODES_PER_SEED:
        raise HarnessError(f"env {env} of the RL expert has used its {EPISODES_PER_SEED} training layouts")
    return RL_TRAINING_SEED_BASE + (seed * MAX_RL_ENVS + env) * EPISODES_PER_SEED + index


def rl_selection_episode_seed(seed: int, index: int) -> int:
    """Episode `index` of the measurements that select the RL expert of seed `seed` (its best agent)."""
    _check(seed, index)
    return RL_SELECTION_SEED_BASE + seed * EPISODES_PER_SEED + index
