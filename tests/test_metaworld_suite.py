"""Meta-World adapter: metric depth, camera model, seeding of object/goal positions."""

import numpy as np
import pytest
from helpers import ray_depths, rendered_and_ray_cast_depths

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def env(metaworld_suite):
    env = metaworld_suite.make_env("button-press-topdown", image_size=(96, 128))
    yield env
    env.close()


def test_observation_shapes_and_types(env):
    obs = env.reset(3)
    assert obs["rgb"].shape == (96, 128, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (96, 128) and obs["depth"].dtype == np.float32
    assert obs["proprio"].shape == (4,)
    assert obs["state"].shape == (39,)
    np.testing.assert_allclose(obs["proprio"][:3], env._env.get_endeff_pos(), atol=1e-5)


def test_depth_is_metric_and_camera_model_matches_geometry(env):
    env.reset(5)
    obs, _, _ = env.step(np.zeros(4))
    rendered, truth = rendered_and_ray_cast_depths(env, obs["depth"])
    hit = np.isfinite(truth)
    # A pixel reads 0 ("no return") exactly where its ray leaves the scene.
    assert np.mean(hit == (rendered > 0)) > 0.99
    valid = hit & (rendered > 0)
    assert valid.mean() > 0.3
    error = np.abs(rendered[valid] - truth[valid])
    # Silhouette pixels may hit a neighbour surface; the bulk must agree to well under a millimetre.
    assert np.median(error) < 1e-4, np.median(error)
    assert np.mean(error < 1e-3) > 0.95
    assert 0.3 < np.median(truth[valid]) < 3.0  # metres, not a [0, 1] z-buffer


def test_upright_rotation_is_in_the_camera_model(metaworld_suite, env):
    """With the 180° rotation undone, the camera model must no longer match the image."""
    env.reset(5)
    obs, _, _ = env.step(np.zeros(4))
    camera = env.camera_model()
    flipped = obs["depth"][::-1, ::-1]
    rng = np.random.default_rng(1)
    pixels = np.stack([rng.integers(2, 126, 200), rng.integers(2, 94, 200)], axis=1)
    truth = ray_depths(env, camera, pixels)
    valid = np.isfinite(truth)
    assert np.median(np.abs(flipped[pixels[:, 1], pixels[:, 0]][valid] - truth[valid])) > 0.01
    assert np.median(np.abs(obs["depth"][pixels[:, 1], pixels[:, 0]][valid] - truth[valid])) < 1e-4


def _layout(obs):
    return obs["state"][4:7].copy(), obs["state"][-3:].copy()  # object position, goal position


@pytest.mark.parametrize("task", ["button-press-topdown", "pick-place"])
def test_seed_controls_object_and_goal_positions(metaworld_suite, task):
    env = metaworld_suite.make_env(task, render=False)
    try:
        first = _layout(env.reset(11))
        for _ in range(20):
            env.step(np.ones(4))
        env.reset(12)
        again = _layout(env.reset(11))
        other = _layout(env.reset(12))
    finally:
        env.close()
    fresh_env = metaworld_suite.make_env(task, render=False)
    try:
        fresh = _layout(fresh_env.reset(11))
    finally:
        fresh_env.close()
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(first, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.linalg.norm(first[0] - other[0]) + np.linalg.norm(first[1] - other[1]) > 1e-3


def test_same_seed_same_first_frame(metaworld_suite, env):
    a = env.reset(21)
    env.step(np.ones(4))
    b = env.reset(21)
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    np.testing.assert_array_equal(a["depth"], b["depth"])


def test_expert_succeeds_and_success_is_reported(metaworld_suite):
    from harness.data.collect import expert_success

    stats = expert_success(metaworld_suite, "reach", 3, seed=0)
    assert stats.attempts == 3 and stats.successes >= 2 and stats.expert == "scripted"


def test_unknown_task_and_camera(metaworld_suite):
    from harness.errors import HarnessError

    with pytest.raises(HarnessError, match="unknown task 'no-such-task'"):
        metaworld_suite.make_env("no-such-task")
    with pytest.raises(HarnessError, match="unknown camera"):
        metaworld_suite.make_env("reach", camera="nope")


def test_an_env_asked_for_no_image_skips_rendering_and_steps_the_same(metaworld_suite):
    """A blind policy's evaluation env renders nothing (until an episode is recorded for its video),
    and its episodes are the same as a rendering env's: rendering never touches the physics."""
    rendering = metaworld_suite.make_env("button-press-topdown", image_size=(32, 32))
    blind = metaworld_suite.make_env("button-press-topdown", image_size=(32, 32))
    try:
        blind.observe_only(("proprio",))
        rng = np.random.default_rng(0)
        seen, unseen = rendering.reset(11), blind.reset(11)
        assert "rgb" in seen and "rgb" not in unseen and "depth" not in unseen
        for _ in range(20):
            action = rng.uniform(-1, 1, 4)
            seen, _, _ = rendering.step(action)
            unseen, _, _ = blind.step(action)
            np.testing.assert_array_equal(seen["state"], unseen["state"])
        blind.observe_only(("proprio", "rgb"))  # an episode recorded for its video
        assert blind.reset(11)["rgb"].shape == (32, 32, 3)
    finally:
        rendering.close()
        blind.close()
