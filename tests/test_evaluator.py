"""Evaluation is a function of the weights and the episode seeds: the policy's sampling noise in an
episode comes from that episode's seed, whichever worker runs it and whatever ran before; episodes
run side by side in lockstep (`eval.batch`) are a function of their group's seeds."""

import pytest
from helpers import require_torch_extra

require_torch_extra()

import torch  # noqa: E402

from harness.budgets import resolve  # noqa: E402
from harness.evaluate.evaluator import SYNC, _run_episodes, episode_rng  # noqa: E402


def test_an_episodes_noise_depends_on_its_seed_alone_and_the_callers_stream_is_kept():
    torch.manual_seed(0)
    with episode_rng(1_000_000_007, "cpu"):
        first = torch.randn(4)
    before = torch.random.get_rng_state()
    torch.randn(100)  # whatever ran before in this process (another episode, training)
    with episode_rng(1_000_000_007, "cpu"):
        again = torch.randn(4)
    assert torch.equal(first, again)
    torch.manual_seed(0)
    torch.randn(100)
    expected_next = torch.randn(1)
    torch.random.set_rng_state(before)
    torch.randn(100)
    with episode_rng(5, "cpu"):
        torch.randn(10)
    assert torch.equal(torch.randn(1), expected_next)  # the episode's draws did not advance the caller's stream


@pytest.mark.sim
def test_an_evaluation_leaves_the_training_stream_as_it_was():
    """In-process evaluation (one worker) between training epochs must not shift training's noise."""
    from helpers import policy_context_for_tests

    from harness import registry
    from harness.policy_factory import build_policy
    from harness.suites.base import SuiteConfig

    config = resolve("smoke", "smoke", "dp")
    suite = registry.get("suites", "metaworld")(SuiteConfig.packaged("smoke"))
    policy = build_policy(config, policy_context_for_tests(config))
    policy.eval()
    env = suite.make_env("button-press-topdown", image_size=tuple(config.image_size), camera=config.camera)
    try:
        torch.manual_seed(3)
        state = torch.random.get_rng_state()
        results = _run_episodes([env], policy, config, [1_000_000_000, 1_000_000_001], None, 0, SYNC, "cpu")
        assert torch.equal(torch.random.get_rng_state(), state)
        assert [r.seed for r in results] == [1_000_000_000, 1_000_000_001]
    finally:
        env.close()


@pytest.mark.sim
def test_lockstep_evaluation_is_reproducible_keeps_the_seed_order_and_the_training_stream(tmp_path):
    """Episodes in lockstep groups (eval.batch 3 over 4 seeds: a group of 3, then 1) come back in seed
    order, the same on a second evaluation, with the caller's random stream untouched; without
    point clouds computed for an image policy."""
    import dataclasses

    from helpers import policy_context_for_tests

    from harness import registry
    from harness.policy_factory import build_policy
    from harness.suites.base import SuiteConfig

    config = resolve("smoke", "smoke", "dp")
    config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, batch=3, max_episode_steps=12))
    suite = registry.get("suites", "metaworld")(SuiteConfig.packaged("smoke"))
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config)).eval()
    envs = []
    for _ in range(3):
        env = suite.make_env("button-press-topdown", image_size=tuple(config.image_size), camera=config.camera)
        env.observe_only(policy.obs_keys)
        envs.append(env)
    seeds = [1_000_000_000 + i for i in range(4)]
    try:
        assert "point_cloud_ideal" not in envs[0].observation_keys
        assert "point_cloud_ideal" not in envs[0].reset(seeds[0])
        torch.manual_seed(3)
        state = torch.random.get_rng_state()
        first = _run_episodes(envs, policy, config, seeds, str(tmp_path / "videos"), 1, SYNC, "cpu")
        assert torch.equal(torch.random.get_rng_state(), state)
        again = _run_episodes(envs, policy, config, seeds, None, 0, SYNC, "cpu")
        assert [r.seed for r in first] == seeds
        assert [(r.success, r.length) for r in first] == [(r.success, r.length) for r in again]
        assert all(r.length == 12 for r in first)  # an untrained policy runs to the cap
        assert [p.name for p in (tmp_path / "videos").iterdir()] == [f"seed_{seeds[0]}_fail.mp4"]
    finally:
        for env in envs:
            env.close()


@pytest.mark.parametrize("policy_name,sampler", [("dp", "ddim"), ("h3dp", "ddim"), ("dp", "ddpm")])
def test_an_episode_draws_the_same_noise_in_a_lockstep_batch_as_alone(policy_name, sampler):
    """`noise_per_row` gives each batch row its episode's generator: a window's chunk predicted beside
    batch-mates equals, to float rounding, the chunk it gets alone under `episode_rng` (the one-at-a-
    time path), for DDIM (noise at a^T only) and DDPM (noise at every step); mismatched rows are refused."""
    import dataclasses

    import numpy as np
    from helpers import policy_context_for_tests

    from harness.evaluate.executors import predict_chunks
    from harness.policy_factory import build_policy
    from policies.common.diffusion import noise_per_row

    config = resolve("smoke", "smoke", policy_name)
    config = dataclasses.replace(config, diffusion={**config.diffusion, "sampler": sampler})
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config)).eval()
    h, w = config.image_size
    rng = np.random.default_rng(0)
    windows = [{"rgb": rng.integers(0, 255, (2, h, w, 3), dtype=np.uint8),
                "depth": rng.uniform(0.5, 2.0, (2, h, w)).astype(np.float32),
                "proprio": rng.normal(size=(2, 4)).astype(np.float32)} for _ in range(3)]
    windows = [{key: window[key] for key in policy.obs_keys} for window in windows]
    seeds = [1_000_000_000, 1_000_000_001, 1_000_000_002]
    alone = []
    for seed, window in zip(seeds, windows, strict=True):
        with episode_rng(seed, "cpu"):
            alone.append(predict_chunks(policy, [window], "cpu", config.horizons.obs_horizon)[0])
            alone.append(predict_chunks(policy, [window], "cpu", config.horizons.obs_horizon)[0])  # its 2nd chunk
    generators = [torch.Generator().manual_seed(seed) for seed in seeds]
    together = []
    for _ in range(2):
        with noise_per_row(generators):
            together.append(predict_chunks(policy, windows, "cpu", config.horizons.obs_horizon))
    for i in range(3):
        for chunk in (0, 1):
            np.testing.assert_allclose(together[chunk][i], alone[2 * i + chunk], atol=1e-4)
    assert not np.allclose(together[0][0], together[0][1], atol=1e-3)  # the rows' noise differs
    with noise_per_row(generators[:2]), pytest.raises(ValueError, match="2 generators for a batch of 3"):
        predict_chunks(policy, windows, "cpu", config.horizons.obs_horizon)


@pytest.mark.sim
def test_worker_evaluations_wait_unless_they_overlap_and_agree_either_way(tmp_path):
    """Through the worker pool, an evaluation without `eval.overlap` has ended when `submit` returns
    (training waits for it); with it, `submit` hands back a running one whose result is the same
    episodes, outcome for outcome."""
    import dataclasses

    from helpers import policy_context_for_tests

    from harness import registry
    from harness.evaluate.evaluator import Evaluator
    from harness.policy_factory import build_policy
    from harness.runs import RunDir
    from harness.suites.base import SuiteConfig

    config = resolve("smoke", "smoke", "dp")
    suite = registry.get("suites", "metaworld")(SuiteConfig.packaged("smoke"))
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config))
    results = {}
    for overlap in (False, True):
        run_config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, workers=2, episodes=4,
                                                                          max_episode_steps=10, overlap=overlap))
        run_dir = RunDir(tmp_path / str(overlap))
        run_dir.path.mkdir()
        evaluator = Evaluator(run_config, suite, "button-press-topdown", policy_context_for_tests(config), 0, run_dir)
        try:
            pending = evaluator.submit(policy)
            if not overlap:
                assert pending.done()
            results[overlap] = pending.result()
        finally:
            evaluator.close()
    assert [(e.seed, e.success, e.length) for e in results[False].episodes] == \
        [(e.seed, e.success, e.length) for e in results[True].episodes]
    assert results[True].seconds > 0 and results[True].cpu_seconds > 0
