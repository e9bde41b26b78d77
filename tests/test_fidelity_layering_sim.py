"""Depth-aware layering keeps the task (issue 12): with the suite's [d_min, d_max], Eq. 1's far band
N, which Algorithm 1 drops, holds no pixel of a task object, goal marker or the arm for any N in
1..6, nor the goal position, and for N = 1 nothing but floor and no-return pixels: N = 1 is "w/o
depth layering". Which pixel shows what comes from MuJoCo's segmentation rendering of the frames
the policy sees, along expert rollouts; the layers are H3DP's own (`layer_images`)."""

import dataclasses

import numpy as np
import pytest
from helpers import require_torch_extra

pytestmark = pytest.mark.sim

torch = require_torch_extra()

from harness.budgets import resolve  # noqa: E402
from harness.data.collect import make_expert  # noqa: E402
from harness.policy_factory import build_policy, policy_context  # noqa: E402

TASKS = ["button-press-topdown", "drawer-open", "sweep", "pick-place"]
IMAGE_SIZE = (128, 128)  # the paper's Meta-World frames
LAYER_COUNTS = range(1, 7)
# Bodies (by their root) that are scene rather than task: floor (world), table, walls, robot, mocap weld.
SCENE = {"world": "floor", "tablelink": "table", "RetainingWall": "wall", "base": "robot", "mocap": "mocap"}


def pixel_classes(mujoco, model):
    """Class of every geom and site: floor/table/wall/robot/mocap, `arm` (the robot from its arm base
    on: arm, head, gripper), or `object` (geoms of task bodies; sites off the robot, e.g. goal markers)."""
    def name(body):
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)

    def on_arm(body):
        while body:
            if name(body) == "right_arm_base_link":
                return True
            body = model.body_parentid[body]
        return False

    def classify(body, is_site):
        root = name(model.body_rootid[body])
        if root == "base":
            return "arm" if on_arm(body) else "robot"
        return "object" if is_site or root not in SCENE else SCENE[root]

    geoms = np.array([classify(model.geom_bodyid[g], False) for g in range(model.ngeom)])
    sites = np.array([classify(model.site_bodyid[s], True) for s in range(model.nsite)])
    return geoms, sites


def rollout_frames(suite, task, seeds=(0, 1), every=20, camera=None):
    """(depth (H, W), class per pixel (H, W), goal depth along the optical axis) along expert episodes."""
    import mujoco

    env = suite.make_env(task, image_size=IMAGE_SIZE, camera=camera)
    camera = env.camera_model()
    renderer = mujoco.Renderer(env.model, *IMAGE_SIZE)
    renderer.enable_segmentation_rendering()
    camera_id = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA,
                                  suite.config.cameras[camera.name].get("model_camera", camera.name))
    rotate = bool(suite.config.cameras[camera.name].get("rotate_180", False))
    geoms, sites = pixel_classes(mujoco, env.model)
    rotation, position = camera.cam_to_world[:3, :3], camera.cam_to_world[:3, 3]
    frames = []
    try:
        for seed in seeds:
            _, expert = make_expert(suite, None, task)
            expert.reset()
            obs, done, step = env.reset(10_000 + seed), False, 0
            while True:
                if step % every == 0 or done:
                    renderer.update_scene(env.data, camera=camera_id)
                    segmentation = renderer.render()  # (H, W, 2): object id, object type
                    if rotate:  # as the suite turns corner2's frames upright
                        segmentation = segmentation[::-1, ::-1]
                    ids, types = segmentation[..., 0], segmentation[..., 1]
                    labels = np.full(IMAGE_SIZE, "none", dtype=object)
                    is_geom, is_site = types == int(mujoco.mjtObj.mjOBJ_GEOM), types == int(mujoco.mjtObj.mjOBJ_SITE)
                    labels[is_geom] = geoms[ids[is_geom]]
                    labels[is_site] = sites[ids[is_site]]
                    goal_depth = float((rotation.T @ (obs["state"][-3:] - position))[2])  # goal-observable state
                    frames.append((obs["depth"].copy(), labels, goal_depth))
                if done or step >= 150:
                    break
                obs, done, _ = env.step(expert.act(obs))
                step += 1
    finally:
        renderer.close()
        env.close()
    return frames


@pytest.fixture(scope="module")
def h3dp_by_layers(metaworld_suite):
    config = resolve("cpu", "metaworld", "h3dp")
    policies = {}
    for n in LAYER_COUNTS:
        variant = dataclasses.replace(config, policy_options={**config.policy_options, "n_layers": n})
        policies[n] = build_policy(variant, policy_context(variant, metaworld_suite.config, 4, 4)).eval()
    return policies


def encoded_mask(policy, depth: np.ndarray) -> np.ndarray:
    """Pixels that land in an encoded layer image (with white RGB, a kept pixel is non-zero)."""
    depth_t = torch.from_numpy(depth)[None].float()
    layers = policy.layer_images(torch.ones(1, 3, *depth.shape), depth_t)  # (1, M, 4, H, W)
    return (layers[0, :, :3].amax(dim=(0, 1)) > 0).numpy()


@pytest.mark.parametrize("task", TASKS)
def test_every_task_object_lies_in_an_encoded_layer(metaworld_suite, h3dp_by_layers, task):
    frames = rollout_frames(metaworld_suite, task)
    in_view = [int((labels == "object").sum()) > 5 for _, labels, _ in frames]
    assert len(frames) >= 4 and sum(in_view) >= len(frames) / 2  # the test sees the objects
    for depth, labels, goal_depth in frames:
        relevant = (labels == "object") | (labels == "arm")
        for n, policy in h3dp_by_layers.items():
            encoded = encoded_mask(policy, depth)
            lost = relevant & ~encoded
            assert not lost.any(), (n, sorted(set(labels[lost])), depth[lost].max())
            assert encoded_mask(policy, np.full((1, 1), goal_depth, dtype=np.float32)).all(), (n, goal_depth)
        dropped = ~encoded_mask(h3dp_by_layers[1], depth)  # N = 1: the far band is only background
        assert set(labels[dropped]) <= {"floor", "none"}, sorted(set(labels[dropped]))


@pytest.mark.parametrize("task", TASKS[:2])
def test_dp3s_camera_placement_keeps_objects_and_goals_in_its_encoded_layers(metaworld_suite, task):
    """3D Diffusion Policy's corner2 placement (`--camera corner2-dp3`) with its own depth range."""
    config = dataclasses.replace(resolve("cpu", "metaworld", "h3dp"), camera="corner2-dp3")
    frames = rollout_frames(metaworld_suite, task, seeds=(0,), camera="corner2-dp3")
    assert sum(int((labels == "object").sum()) > 5 for _, labels, _ in frames) >= len(frames) / 2
    for n in LAYER_COUNTS:
        variant = dataclasses.replace(config, policy_options={**config.policy_options, "n_layers": n})
        context = policy_context(variant, metaworld_suite.config, 4, 4)
        assert context.depth_range_m == (0.5, 3.5)
        policy = build_policy(variant, context).eval()
        for depth, labels, goal_depth in frames:
            lost = (labels == "object") & ~encoded_mask(policy, depth)
            assert not lost.any(), (n, depth[lost].max())
            assert encoded_mask(policy, np.full((1, 1), goal_depth, dtype=np.float32)).all(), (n, goal_depth)
