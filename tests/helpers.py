"""Shared test helpers (real code paths only)."""

import numpy as np


def assert_learns_on_fixed_batch(policy, batch, steps: int = 60, lr: float = 3e-3, ratio: float = 0.8) -> None:
    """A few optimiser steps must cut the loss on one fixed batch (noise and timesteps seeded)."""
    import torch

    optimizer = torch.optim.AdamW(policy.parameters(), lr=lr)

    def mean_loss() -> float:
        torch.manual_seed(1)
        return float(np.mean([policy.compute_loss(batch)[0].item() for _ in range(4)]))

    before = mean_loss()
    for _ in range(steps):
        loss, _ = policy.compute_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after = mean_loss()
    assert after < ratio * before, (before, after)


def require_torch_extra():
    """Skip the calling module unless the `torch` extra (torch, diffusers, scikit-learn) is installed."""
    import pytest

    for module in ("diffusers", "sklearn"):
        pytest.importorskip(module)
    return pytest.importorskip("torch")


def write_random_store(path, image_size, episodes: int = 3, length: int = 12):
    """A small demo store of random frames (4-D actions and proprio), through the real writer."""
    from harness.data.demo_store import DemoDataset, DemoWriter

    h, w = image_size
    rng = np.random.default_rng(0)
    with DemoWriter(path, {}) as writer:
        for episode in range(episodes):
            writer.add_episode({"rgb": rng.integers(0, 255, (length, h, w, 3), dtype=np.uint8),
                                "depth": 1 + rng.random((length, h, w), dtype=np.float32),
                                "proprio": rng.random((length, 4), dtype=np.float32),
                                "action": rng.random((length, 4), dtype=np.float32)}, seed=episode)
        writer.commit()
    return DemoDataset(path)


def policy_context_for_tests(config, depth_range_m=(1.0, 2.2), action_dim: int = 4, proprio_dim: int = 4):
    """The production PolicyContext for a random store: Meta-World's suite config with the depth
    range of the store's frames."""
    import dataclasses

    from harness.policy_factory import policy_context
    from harness.suites.base import SuiteConfig

    suite_config = dataclasses.replace(SuiteConfig.packaged("metaworld"), depth_range_m=tuple(depth_range_m))
    return policy_context(config, suite_config, action_dim, proprio_dim)


def ray_depths(env, camera, pixels, visible_groups=(0, 1, 2)):
    """True z-depth per pixel from MuJoCo ray casts against the rendered geom groups."""
    import mujoco

    geomgroup = np.array([int(g in visible_groups) for g in range(6)], dtype=np.uint8)
    k_inv = np.linalg.inv(camera.intrinsics)
    rotation, origin = camera.cam_to_world[:3, :3], camera.cam_to_world[:3, 3]
    depths = []
    for u, v in pixels:
        ray_cam = k_inv @ np.array([u, v, 1.0])  # z = 1 in the camera frame
        direction = rotation @ ray_cam
        length = np.linalg.norm(direction)
        geom = np.zeros(1, dtype=np.int32)
        distance = mujoco.mj_ray(env.model, env.data, origin, direction / length, geomgroup, 1, -1, geom)
        depths.append(distance / length if distance >= 0 else np.nan)  # distance/|ray| = z
    return np.array(depths)


def rendered_and_ray_cast_depths(env, depth, n=300, seed=0, visible_groups=(0, 1, 2)):
    """Rendered depth and ray-cast truth at n random pixels (2 px from the border) of one frame."""
    height, width = depth.shape
    rng = np.random.default_rng(seed)
    pixels = np.stack([rng.integers(2, width - 2, n), rng.integers(2, height - 2, n)], axis=1)
    return depth[pixels[:, 1], pixels[:, 0]], ray_depths(env, env.camera_model(), pixels, visible_groups)


def copy_run_as_current_code(source, destination):
    """A committed run directory copied as if this checkout's policy code had trained it (today's
    policy-files hash stamped into its record): the report's tests pin the report's rules, whatever
    the policy files became after the committed study ran (which marks its rows `older code`)."""
    import json
    import shutil

    from harness.policy_factory import policy_source_hash

    shutil.copytree(source, destination)
    path = destination / "run.json"
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "policy_source_hash": policy_source_hash(record["policy"])}))


def write_robomimic_file(path, steps: int = 3, state_dim: int = 10, edit=None):
    """A robomimic-shaped HDF5 file: one Lift demo of `steps` zero states (`state_dim` wide: Lift's
    model has 10, another model's more) and 7-d actions, changed by `edit(file)` when given."""
    import json

    import h5py

    with h5py.File(path, "w") as file:
        data = file.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Lift"})
        demo = data.create_group("demo_0")
        demo.create_dataset("states", data=np.zeros((steps, state_dim)))
        demo.create_dataset("actions", data=np.zeros((steps, 7)))
        if edit is not None:
            edit(file)
    return path
