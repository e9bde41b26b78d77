"""Point clouds from depth (back-projection, crops, farthest-point sampling) and the DP3 policy."""

import numpy as np
import pytest
from helpers import assert_learns_on_fixed_batch, policy_context_for_tests, require_torch_extra

from harness.suites.base import CameraModel
from harness.suites.pointcloud import PointCloudSpec, backproject, crop, farthest_point_sample, point_clouds


def camera(height=4, width=6, focal=2.0, cam_to_world=None):
    k = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])
    return CameraModel("test", height, width, k, np.eye(4) if cam_to_world is None else cam_to_world)


def test_backprojection_of_a_synthetic_depth_map():
    depth = np.zeros((4, 6))
    depth[0, 0] = 2.0  # top-left pixel
    depth[3, 5] = 1.0  # bottom-right pixel
    depth[1, 2] = 4.0
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # camera looks along world +x, image up = world +z
    pose[:3, 3] = [1.0, 2.0, 3.0]
    points = backproject(depth, camera(cam_to_world=pose))
    # Camera frame: ((u - cx) z / f, (v - cy) z / f, z) with cx = 2.5, cy = 1.5, f = 2.
    expected_cam = np.array([[-2.5, -1.5, 2.0], [-1.0, -1.0, 4.0], [1.25, 0.75, 1.0]])
    expected_world = expected_cam @ pose[:3, :3].T + pose[:3, 3]
    np.testing.assert_allclose(points, expected_world)
    np.testing.assert_allclose(points[0], [3.0, 4.5, 4.5])  # 2 m ahead, left and up of the camera


def test_crop_keeps_and_removes_the_expected_points():
    points = np.array([[0, 0, 0.5], [0, 0, -0.1], [2, 0, 0.5], [0.5, 0.5, 0.99], [0.5, 0.5, 1.01]])
    kept = crop(points, (-1, -1, 0.0), (1, 1, 1.0))
    np.testing.assert_array_equal(kept, points[[0, 3]])


def test_fps_returns_distinct_points_covering_the_cloud():
    pytest.importorskip("fpsample")
    rng = np.random.default_rng(0)
    # A dense blob and a few far outliers: FPS must reach the outliers, a random subset rarely does.
    cloud = np.concatenate([rng.normal(0, 0.05, (5000, 3)), [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, -1]]])
    sample = farthest_point_sample(cloud, 64)
    assert sample.shape == (64, 3) and len(np.unique(sample, axis=0)) == 64
    assert all(any(np.allclose(s, o) for s in sample) for o in cloud[-4:])

    def coverage(subset):  # the farthest any cloud point lies from its nearest sample
        return np.sqrt(((cloud[:, None] - subset[None]) ** 2).sum(-1)).min(1).max()

    assert coverage(sample) < 0.5 * coverage(cloud[rng.choice(len(cloud), 64, replace=False)])
    np.testing.assert_array_equal(farthest_point_sample(cloud, 64), sample)  # deterministic


def test_small_and_empty_clouds_are_padded():
    pytest.importorskip("fpsample")
    assert farthest_point_sample(np.zeros((0, 3)), 8).shape == (8, 3)
    few = np.arange(9, dtype=np.float32).reshape(3, 3)
    padded = farthest_point_sample(few, 8)
    assert padded.shape == (8, 3) and len(np.unique(padded, axis=0)) == 3


def test_point_clouds_per_variant():
    pytest.importorskip("fpsample")
    depth = np.full((4, 6), 2.0)
    spec = PointCloudSpec.from_config({"n_points": 5, "crops": {"all": [[-9, -9, -9], [9, 9, 9]],
                                                                "left": [[-9, -9, -9], [0.0, 9, 9]]}})
    clouds = point_clouds(depth, camera(), spec)
    assert set(clouds) == {"point_cloud_all", "point_cloud_left"} == set(spec.keys())
    assert (clouds["point_cloud_left"][:, 0] <= 0).all() and clouds["point_cloud_all"][:, 0].max() > 0


@pytest.mark.sim
def test_env_clouds_match_between_collection_and_evaluation(metaworld_suite, tmp_path):
    """The stored cloud of a demo's first frame equals the one the env builds on line."""
    from harness.data.collect import collect
    from harness.data.demo_store import DemoDataset

    collect(metaworld_suite, "button-press-topdown", 1, 0, tmp_path / "d.zarr", image_size=(64, 64), progress=False)
    dataset = DemoDataset(tmp_path / "d.zarr")
    env = metaworld_suite.make_env("button-press-topdown", image_size=(64, 64))
    try:
        obs = env.reset(int(dataset.episode_seeds[0]))
    finally:
        env.close()
    for key in ("point_cloud_ideal", "point_cloud_no_ideal"):
        np.testing.assert_array_equal(dataset.read(key, 0, 1)[0], obs[key])
    ideal, no_ideal = obs["point_cloud_ideal"], obs["point_cloud_no_ideal"]
    assert ideal[:, 2].min() >= 0.01  # the table surface (z = 0) is cropped away
    assert (np.abs(no_ideal[:, 2]) < 0.005).mean() > 0.2  # ... and kept without ideal segmentation


def test_dp3_learns_on_a_fixed_batch_and_is_order_invariant():
    torch = require_torch_extra()
    from harness.budgets import resolve
    from harness.policy_factory import build_policy

    config = resolve("smoke", "metaworld", "dp3")
    assert config.diffusion["prediction_type"] == "sample"
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config, (1.4, 2.6)))
    policy.fit_normalizer({k: {"min": -np.ones(4), "max": np.ones(4)} for k in ("action", "proprio")})
    assert policy.obs_keys == ("point_cloud_ideal", "proprio")
    batch = {"point_cloud_ideal": torch.rand(8, 2, 64, 3), "proprio": torch.randn(8, 2, 4),
             "action": torch.rand(8, 4, 4) * 2 - 1}
    shuffled = {**batch, "point_cloud_ideal": batch["point_cloud_ideal"][:, :, torch.randperm(64)]}
    torch.testing.assert_close(policy.encode(batch), policy.encode(shuffled))
    assert_learns_on_fixed_batch(policy, batch)
    policy.eval()
    assert policy.predict_action({k: v[:1] for k, v in batch.items() if k != "action"}).shape == (1, 4, 4)
