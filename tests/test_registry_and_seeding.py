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
