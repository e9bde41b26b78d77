import pytest

from harness import registry, seeding
from harness.errors import HarnessError


def test_builtins_are_discoverable_without_importing_simulators():
    assert "metaworld" in registry.names("suites")
    assert "metaworld-scripted" in registry.names("experts")


def test_unknown_names_list_the_known_ones():
    with pytest.raises(HarnessError, match="unknown policy 'nope'; known:"):
        registry.get("policies", "nope")
    with pytest.raises(HarnessError, match="unknown suite 'nope'; known: .*metaworld"):
        registry.get("suites", "nope")


def test_lookups_are_cached_and_kinds_are_checked():
    assert registry.get("experts", "metaworld-scripted") is registry.get("experts", "metaworld-scripted")
    with pytest.raises(ValueError, match="unknown registry kind"):
        registry.names("baselines")


def test_demo_and_eval_seed_ranges_are_disjoint():
    demo = {seeding.demo_episode_seed(s, i) for s in (0, 1, seeding.MAX_SEED) for i in (0, 1, 99_999)}
    evals = {seeding.eval_episode_seed(s, i) for s in (0, 1, seeding.MAX_SEED) for i in (0, 1, 99_999)}
    assert not demo & evals
    assert max(demo) < seeding.EVAL_SEED_BASE <= min(evals)
    with pytest.raises(HarnessError):
        seeding.demo_episode_seed(seeding.MAX_SEED + 1, 0)
    with pytest.raises(HarnessError):
        seeding.eval_episode_seed(0, seeding.EPISODES_PER_SEED)


def test_rl_experts_train_and_are_selected_on_ranges_of_their_own():
    """Training layouts: one block per (seed, env), none shared between experts of other seeds or env
    counts; selection layouts: their own range; neither meets the demo or evaluation ranges."""
    extremes = (0, 1, seeding.EPISODES_PER_SEED - 1)
    training = [seeding.rl_training_episode_seed(s, e, i) for s in (0, 1, seeding.MAX_RL_SEED)
                for e in (0, 1, seeding.MAX_RL_ENVS - 1) for i in extremes]
    selection = [seeding.rl_selection_episode_seed(s, i) for s in (0, 1, seeding.MAX_SEED) for i in extremes]
    assert len(set(training)) == len(training) and len(set(selection)) == len(selection)
    assert 2 * seeding.EVAL_SEED_BASE <= min(training) <= max(training) < seeding.RL_SELECTION_SEED_BASE
    assert seeding.RL_SELECTION_SEED_BASE <= min(selection) <= max(selection) < 2 ** 32
    first, second = (seeding.rl_training_episode_seed(0, env, 0) for env in (0, 1))
    assert second - first == seeding.EPISODES_PER_SEED
    # Seed 1's envs start after seed 0's 64 blocks, whatever env count either used.
    assert seeding.rl_training_episode_seed(1, 0, 0) > seeding.rl_training_episode_seed(0, seeding.MAX_RL_ENVS - 1, 0)
    for bad in [(seeding.MAX_RL_SEED + 1, 0, 0), (0, seeding.MAX_RL_ENVS, 0), (0, 0, seeding.EPISODES_PER_SEED)]:
        with pytest.raises(HarnessError):
            seeding.rl_training_episode_seed(*bad)
