"""Meta-World (metaworld 3.x, v3 envs on MuJoCo) with RGB and metric depth from one camera.

Seeding: Meta-World ignores ``reset(seed=)`` (Metaworld issues #555/#496) and its MT1 benchmark
draws from 50 fixed layouts. We use the goal-observable v3 classes with ``seeded_rand_vec``, and
before every episode reset the MuJoCo data and reseed the env's generator with the episode seed,
so object and goal positions are a function of that seed alone, whatever ran before.
"""

from __future__ import annotations

from importlib.metadata import version
from typing import Any

import numpy as np

from harness import gl
from harness.errors import HarnessError
from harness.suites.base import Suite, SuiteConfig
from harness.suites.mujoco_camera import MujocoSuiteEnv

# The first 4 entries of Meta-World's observation: end-effector xyz and gripper opening.
PROPRIO_DIM = 4
# Then the first task object's position (each v3 env's _get_pos_objects: the button, the drawer handle,
# the peg, the hammer...), before its quaternion.
OBJECT_POSITION = slice(4, 7)


def import_metaworld():
    gl.ensure_backend()
    try:
        import metaworld  # noqa: F401
        import mujoco
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE
    except ImportError as exc:
        raise HarnessError(
            f"Meta-World is not installed ({exc}); install it with: pip install -e '.[metaworld]'"
        ) from exc
    except Exception as exc:  # MuJoCo raises a plain RuntimeError/AttributeError for a bad GL backend
        raise HarnessError(
            f"MuJoCo failed to load with MUJOCO_GL={gl.ensure_backend()} ({exc}); run `harness doctor`"
        ) from exc
    return mujoco, ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE


class MetaWorldEnv(MujocoSuiteEnv):
    action_dim = 4

    def __init__(self, task: str, config: SuiteConfig, *, render: bool, image_size: tuple[int, int],
                 camera: str):
        mujoco, env_classes = import_metaworld()
        self._mujoco = mujoco
        self._env = env_classes[f"{task}-v3-goal-observable"](seed=0)
        self._env._freeze_rand_vec = False
        self._env.seeded_rand_vec = True
        # Meta-World raises if stepped past max_path_length; our cap is its cap.
        self._env.max_path_length = config.max_episode_steps
        self._init_mujoco(self._env.model, self._env.data, config, task, render=render, camera=camera,
                          image_size=image_size)

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        self._mujoco.mj_resetData(self._env.model, self._env.data)
        self._env.seed(int(seed))
        state, _ = self._env.reset()
        return self._observe(state)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        state, reward, _, truncated, info = self._env.step(action)
        info = {**info, "reward": float(reward), "truncated": bool(truncated)}
        return self._observe(state), bool(info["success"]), info

    def _observe(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return self._with_frame({"state": state.astype(np.float64), "proprio": state[:PROPRIO_DIM].astype(np.float32)})


class MetaWorldSuite(Suite):
    """Meta-World v3 (MuJoCo): 21 paper tasks in Medium/Hard/Hard++ plus easy tasks; RGB-D."""

    config_name = "metaworld"
    env_type = MetaWorldEnv

    def versions(self) -> dict[str, str]:
        return {pkg: version(pkg) for pkg in ("metaworld", "mujoco", "gymnasium")}

    def task_object_position(self, task: str, state: np.ndarray) -> np.ndarray:
        return np.asarray(state[OBJECT_POSITION], dtype=np.float64)

    def unavailable(self) -> str | None:
        try:
            import_metaworld()
        except HarnessError as exc:
            return str(exc)
        return None


class SmokeSuite(MetaWorldSuite):
    """Meta-World's easiest task, for end-to-end checks in minutes."""

    config_name = "smoke"
