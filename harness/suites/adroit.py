"""Adroit (gymnasium-robotics 1.4, MuJoCo): the 24-DoF Shadow hand on Door, Hammer, Pen and Relocate,
RGB and metric depth from one camera.

Rendering goes through the same `MujocoRGBDCamera` as the other MuJoCo suites (gymnasium-robotics'
own renderer gives depth as a [0, 1] z-buffer). Layouts: gymnasium's ``reset(seed=)`` reseeds the
env's generator, from which the task draws the door, nail, pen goal or object placement, so a layout
is a function of the episode seed alone.

Success follows the protocol the paper follows for Adroit, 3D Diffusion Policy's runner: every
episode runs its full length and counts as a success when the goal is achieved at its last step
(`info["success"]`: door opened past 1.35 rad, nail driven in, pen aligned with its goal, object at
its target; the criteria of the original Adroit tasks). The suite config's ``success_rule: final``
tells the rollout loop so.

Dense reward (what RL experts learn from): gymnasium-robotics 1.2.1-1.4.2 flipped the sign of the
hand-to-object term of Door, Hammer and Relocate (+0.1 |palm - object| instead of the original
tasks' -0.1 |palm - object|), which pays the hand to move away (Gymnasium-Robotics PR #220; their
fix shipped as the v2 envs of 1.4.3, which is not installable here). With ``simulator_options:
{dense_reward: original}`` (the default) the env restores the original sign; ``installed`` keeps
the installed package's reward.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import version
from typing import Any

import numpy as np

from harness import gl
from harness.errors import HarnessError
from harness.suites.base import Suite, SuiteConfig, read_simulator_options
from harness.suites.mujoco_camera import MujocoSuiteEnv


@dataclass(frozen=True)
class AdroitTask:
    env_id: str
    # The palm and object positions of the hand-to-object reward term whose sign 1.2.1-1.4.2 flipped
    # (read from the unwrapped env as its own step reads them); None where the reward is unaffected.
    approach: Callable[[Any], tuple[np.ndarray, np.ndarray]] | None = None


def _palm_and_handle(env) -> tuple[np.ndarray, np.ndarray]:
    return env.data.site_xpos[env.grasp_site_id], env.data.site_xpos[env.handle_site_id]


def _palm_and_object(env) -> tuple[np.ndarray, np.ndarray]:
    return env.data.site_xpos[env.S_grasp_site_id], env.data.xpos[env.obj_body_id]


TASKS = {
    "door": AdroitTask("AdroitHandDoor-v1", _palm_and_handle),
    "hammer": AdroitTask("AdroitHandHammer-v1", _palm_and_object),
    "pen": AdroitTask("AdroitHandPen-v1"),
    "relocate": AdroitTask("AdroitHandRelocate-v1", _palm_and_object),
}
DENSE_REWARDS = ("original", "installed")


@dataclass(frozen=True)
class AdroitOptions:
    dense_reward: str = "original"  # one of DENSE_REWARDS: the original tasks' reward, or the package's

    def __post_init__(self):
        if self.dense_reward not in DENSE_REWARDS:
            raise ValueError(f"dense_reward {self.dense_reward!r} is not one of {', '.join(DENSE_REWARDS)}")


def import_adroit():
    gl.ensure_backend()
    try:
        import gymnasium as gym
        # At import it prints that the Dense variants' rewards changed in 1.2.1 (the sign this suite
        # restores; every expert records the simulator options, dense_reward among them).
        with contextlib.redirect_stderr(io.StringIO()):
            import gymnasium_robotics
    except ImportError as exc:
        raise HarnessError(
            f"gymnasium-robotics is not installed ({exc}); install it with: pip install -e '.[adroit]'") from exc
    except Exception as exc:  # MuJoCo raises a plain RuntimeError/AttributeError for a bad GL backend
        raise HarnessError(
            f"MuJoCo failed to load with MUJOCO_GL={gl.ensure_backend()} ({exc}); run `harness doctor`") from exc
    gym.register_envs(gymnasium_robotics)
    return gym


class AdroitEnv(MujocoSuiteEnv):
    def __init__(self, task: str, config: SuiteConfig, *, render: bool, image_size: tuple[int, int], camera: str):

        gym = import_adroit()
        # The unwrapped env: our rollout loop owns the episode cap (gymnasium's TimeLimit would too).
        self._env = gym.make(TASKS[task].env_id).unwrapped
        options = read_simulator_options(config, AdroitOptions)
        self._approach = TASKS[task].approach if options.dense_reward == "original" else None
        self.action_dim = int(self._env.action_space.shape[0])
        self._init_mujoco(self._env.model, self._env.data, config, task, render=render, camera=camera,
                          image_size=image_size)

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        state, _ = self._env.reset(seed=int(seed))
        return self._observe(state)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        state, reward, _, _, info = self._env.step(action)
        if self._approach is not None:
            palm, target = self._approach(self._env)
            reward -= 0.2 * float(np.linalg.norm(palm - target))  # +0.1 d becomes the original -0.1 d
        return self._observe(state), bool(info["success"]), {**info, "reward": float(reward)}

    def _observe(self, state: np.ndarray) -> dict[str, np.ndarray]:
        # Proprioception: the hand's (and arm's) joint positions, the first nu entries of qpos in every
        # Adroit model (the object's joints follow).
        return self._with_frame({"state": np.asarray(state, dtype=np.float64),
                                 "proprio": self._data.qpos[:self.action_dim].astype(np.float32)})


class AdroitSuite(Suite):
    """Adroit (gymnasium-robotics, MuJoCo): Door, Hammer, Pen (the paper's) and Relocate; RGB-D."""

    config_name = "adroit"
    env_type = AdroitEnv
    options_type = AdroitOptions

    def __init__(self, config: SuiteConfig | None = None):
        super().__init__(config)
        self.check_simulator_has(TASKS, "Adroit environment")

    def versions(self) -> dict[str, str]:
        return {pkg: version(pkg) for pkg in ("gymnasium-robotics", "gymnasium", "mujoco")}

    def unavailable(self) -> str | None:
        try:
            import_adroit()
        except HarnessError as exc:
            return str(exc)
        return None
