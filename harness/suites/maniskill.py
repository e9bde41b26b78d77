"""ManiSkill3 (SAPIEN): PickCube, StackCube, PegInsertionSide (grasp and align success) and
TurnFaucet with a Panda arm; RGB and metric depth from one camera, on the CPU physics and renderer.

- Rendering is SAPIEN's Vulkan renderer; on a machine without a GPU that is Mesa's lavapipe, which
  must be newer than Debian bookworm's (scripts/setup.sh installs it with the `maniskill` extra).
- Depth comes as int16 millimetres along the optical axis; pixels with nothing within 32.7 m
  overflow to -32768. Here depth is float32 metres with 0 for no return, as in every suite.
- Seeding: `env.reset(seed=s)` draws the layout from s alone (ManiSkill seeds its episode generator
  with it), so demo and evaluation layouts follow the project's disjoint seed ranges.
- Assets live in the project's cache (`cache/maniskill`, or $MS_ASSET_DIR), not the home directory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.metadata import version
from typing import Any

import numpy as np

from harness.errors import HarnessError
from harness.provenance import REPO_ROOT
from harness.schema import from_mapping
from harness.suites.base import CameraModel, RenderingSuiteEnv, Suite, SuiteConfig, read_simulator_options
from harness.suites.pointcloud import PointCloudSpec, point_clouds

SUCCESS_LEVELS = ("success", "grasp")
VULKAN_HINT = ("ManiSkill renders through Vulkan: install libvulkan1 and a Mesa newer than 22.3 "
               "(EXTRAS=...,maniskill bash scripts/setup.sh does it; on Debian bookworm from bookworm-backports)")


def asset_dir() -> str:
    return os.environ.get("MS_ASSET_DIR", str(REPO_ROOT / "cache" / "maniskill"))


def import_maniskill():
    # mani_skill reads MS_ASSET_DIR once, when it is imported.
    os.environ.setdefault("MS_ASSET_DIR", asset_dir())
    try:
        import gymnasium as gym
        import mani_skill.envs  # noqa: F401 - registers the environments
    except ImportError as exc:
        raise HarnessError(f"ManiSkill is not installed ({exc}); install it with: "
                           "pip install -e '.[maniskill]'") from exc
    return gym


@dataclass(frozen=True)
class ManiSkillTask:
    env_id: str | None = None
    max_episode_steps: int = 0
    success: str = "success"
    assets: str | None = None  # a folder under MS_ASSET_DIR the task needs
    unavailable: str | None = None  # why the task cannot exist here at all

    @classmethod
    def from_options(cls, task: str, raw: dict[str, Any], suite: str = "maniskill") -> ManiSkillTask:
        where = f"suite {suite}: simulator_options.tasks.{task}"
        spec = from_mapping(cls, raw, where)
        if spec.unavailable is None and (spec.env_id is None or spec.max_episode_steps < 1):
            raise HarnessError(f"{where}: needs env_id and max_episode_steps >= 1, or `unavailable`")
        if spec.success not in SUCCESS_LEVELS:
            raise HarnessError(f"{where}: success must be one of {', '.join(SUCCESS_LEVELS)}")
        return spec

    def missing(self) -> str | None:
        """Why this task cannot run on this installation, or None."""
        if self.unavailable:
            return self.unavailable
        if self.assets and not os.path.isdir(os.path.join(asset_dir(), self.assets)):
            return (f"its assets are not in {os.path.join(asset_dir(), self.assets)} (an online download: "
                    f"python -m mani_skill.utils.download_asset {self.env_id})")
        return None


@dataclass(frozen=True)
class ManiSkillOptions:
    sim_backend: str  # cpu (physx_cuda needs a GPU)
    render_backend: str
    control_mode: str  # the motion planners' (and ManiSkill's official demos'): pd_joint_pos
    tasks: dict[str, Any]  # task -> its ManiSkillTask fields


def task_specs(config: SuiteConfig) -> dict[str, ManiSkillTask]:
    tasks = read_simulator_options(config, ManiSkillOptions).tasks
    return {task: ManiSkillTask.from_options(task, raw or {}, config.name) for task, raw in tasks.items()}


def _numpy(tree):
    """ManiSkill's batched torch observation (batch of one env) -> the same tree of numpy arrays."""
    if isinstance(tree, dict):
        return {key: _numpy(value) for key, value in tree.items()}
    return tree[0].cpu().numpy()


def camera_model_from(param: dict[str, np.ndarray], name: str, height: int, width: int) -> CameraModel:
    """ManiSkill's `sensor_param` of one camera -> our pinhole model. `extrinsic_cv` is the
    world-to-camera transform in the OpenCV convention; its inverse is the camera's pose.
    `intrinsic_cv` puts the principal point at (W/2, H/2), with pixel centres at half-integers; our
    model indexes pixels (the first one's centre is 0), hence the half-pixel shift. Without it the
    table top back-projected 4-5 mm above z = 0 (tests/test_maniskill_suite.py)."""
    world_to_cam = np.eye(4)
    world_to_cam[:3] = param["extrinsic_cv"]
    intrinsics = np.asarray(param["intrinsic_cv"], dtype=np.float64).copy()
    intrinsics[:2, 2] -= 0.5
    return CameraModel(name, height, width, intrinsics, np.linalg.inv(world_to_cam))


def depth_metres(depth_mm: np.ndarray, max_valid_m: float) -> np.ndarray:
    """(H, W, 1) int16 millimetres -> (H, W) float32 metres, 0 where there is no return: the int16
    overflow (-32768) and anything beyond the suite's cap."""
    depth = depth_mm[..., 0].astype(np.float32) / 1000.0
    depth[(depth <= 0) | (depth > max_valid_m)] = 0.0
    return depth


class ManiSkillEnv(RenderingSuiteEnv):
    action_dim = 8  # pd_joint_pos: 7 arm joint targets and the gripper

    def __init__(self, task: str, config: SuiteConfig, *, render: bool, image_size: tuple[int, int], camera: str):
        gym = import_maniskill()
        spec = task_specs(config)[task]
        missing = spec.missing()
        if missing:
            raise HarnessError(f"maniskill task {task} cannot run here: {missing}")
        if camera not in config.cameras:
            raise HarnessError(f"unknown camera {camera!r}; known: {', '.join(config.cameras)}")
        options = read_simulator_options(config, ManiSkillOptions)
        self.task, self.spec, self.camera = task, spec, camera
        self.max_episode_steps = spec.max_episode_steps
        self.success_rule = config.success_rule
        self._render = render
        self._max_depth = config.max_valid_depth_m
        self._point_clouds = PointCloudSpec.from_config(config.point_cloud) if render and config.point_cloud else None
        self._height, self._width = image_size
        try:
            self._env = gym.make(
                spec.env_id, obs_mode="rgbd" if render else "state_dict", control_mode=options.control_mode,
                sim_backend=options.sim_backend, render_backend=options.render_backend,
                sensor_configs=dict(width=self._width, height=self._height),
                # Our rollout loop owns the episode cap; ManiSkill's own limit never truncates one.
                max_episode_steps=10 * spec.max_episode_steps)
        except RuntimeError as exc:
            raise HarnessError(f"ManiSkill failed to build {spec.env_id} ({exc}); {VULKAN_HINT}; "
                               "run `harness doctor`") from exc
        self._camera_model: CameraModel | None = None
        if render:  # a fixed camera: its model once, from the first observation
            observation, _ = self._env.reset(seed=0)
            param = _numpy(observation["sensor_param"][camera])
            self._camera_model = camera_model_from(param, camera, self._height, self._width)

    @property
    def unwrapped(self):
        """ManiSkill's environment (its scene, agent and task objects)."""
        return self._env.unwrapped

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        # Rebuilding the scene every episode makes the layout a function of the seed alone: a task may
        # draw object sizes when it builds its scene (PegInsertionSide's peg and box), which ManiSkill
        # otherwise does once, at an env's first reset.
        observation, _ = self._env.reset(seed=int(seed), options={"reconfigure": True})
        return self._observe(observation)

    def observe_state(self, state: dict) -> dict[str, np.ndarray]:
        """Set a recorded simulator state (ManiSkill's nested state dict) and observe it."""
        env = self.unwrapped
        env.set_state_dict(state)
        return self._observe(env.get_obs())

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], bool, dict[str, Any]]:
        observation, reward, _, _, info = self._env.step(np.asarray(action, dtype=np.float32)[None])
        success = self._success(info)
        return self._observe(observation), success, {"reward": float(reward[0]), "success": success}

    def _success(self, info: dict[str, Any]) -> bool:
        if self.spec.success == "grasp":
            env = self.unwrapped
            return bool(env.agent.is_grasping(env.peg)[0])
        return bool(info["success"][0])

    def _observe(self, observation: dict[str, Any]) -> dict[str, np.ndarray]:
        env = self.unwrapped
        state = env.get_state()[0].cpu().numpy().astype(np.float64)
        obs = {"state": state, "proprio": self._proprio(observation)}
        if not self._render:
            return obs
        frame = _numpy(observation["sensor_data"][self.camera])
        obs["rgb"] = np.ascontiguousarray(frame["rgb"])
        obs["depth"] = depth_metres(frame["depth"], self._max_depth)
        if self._point_clouds is not None:
            obs.update(point_clouds(obs["depth"], self._camera_model, self._point_clouds))
        return obs

    @staticmethod
    def _proprio(observation: dict[str, Any]) -> np.ndarray:
        """The robot's joint positions and velocities, its gripper pose, and the task's non-visual
        extras (PickCube's goal position, which its camera does not show): the state that ManiSkill's
        image observation modes hand a policy beside the pixels, as its Diffusion Policy baseline
        reads it."""
        agent = _numpy(observation["agent"])
        extra = _numpy(observation["extra"])
        parts = [agent["qpos"], agent["qvel"], extra["tcp_pose"]]
        parts += [np.atleast_1d(extra[key]) for key in ("goal_pos", "is_grasped") if key in extra]
        return np.concatenate([np.asarray(p, dtype=np.float32).ravel() for p in parts])

    @property
    def renders(self) -> bool:
        return self._render

    def camera_model(self) -> CameraModel | None:
        return self._camera_model

    def close(self) -> None:
        self._env.close()


class ManiSkillSuite(Suite):
    """ManiSkill3 on the CPU: PickCube, StackCube, PegInsertionSide (grasp / align), TurnFaucet."""

    config_name = "maniskill"
    env_type = ManiSkillEnv
    options_type = ManiSkillOptions

    def __init__(self, config: SuiteConfig | None = None):
        super().__init__(config)
        self._specs = task_specs(self.config)
        self.check_simulator_has(tuple(self._specs), "ManiSkill environment named in simulator_options.tasks")

    def episode_cap(self, task: str) -> int:
        return self._specs[self.check_task(task)].max_episode_steps

    def task_unavailable(self, task: str) -> str | None:
        return self._specs[self.check_task(task)].missing()

    def versions(self) -> dict[str, str]:
        return {pkg: version(pkg) for pkg in ("mani-skill", "sapien", "mplib")}

    def unavailable(self) -> str | None:
        try:
            import_maniskill()
        except HarnessError as exc:
            return str(exc)
        return None
