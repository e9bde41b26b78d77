"""robosuite (1.5, MuJoCo): Lift, Stack, PickPlaceCan and Door with a Panda arm, RGB and metric depth
from one camera.

Rendering goes through the same `MujocoRGBDCamera` as Meta-World (metric depth checked against ray
casts), not robosuite's own offscreen renderer, whose frames come vertically flipped and whose depth
is a [0, 1] z-buffer. The arm is driven by the controller the suite config names (robosuite's
default OSC_POSE: 6-D end-effector deltas plus the gripper, each in [-1, 1]).

Seeding: robosuite draws robot initialisation noise and object placements from one generator,
`env.rng`, shared by reference with its placement samplers. Before every episode we reseed that
generator in place with the episode seed and reset without reloading the model (`hard_reset=False`),
so the layout is a function of the seed alone, whatever ran before. The model itself (object sizes,
which robosuite draws once when it builds it) comes from a fixed seed, the same in every process:
robosuite's own hard resets would redraw sizes every episode (docs/design-choices.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from importlib.metadata import version
from typing import Any

import numpy as np

from harness import gl
from harness.errors import HarnessError
from harness.suites.base import Suite, SuiteConfig, read_simulator_options
from harness.suites.mujoco_camera import MujocoSuiteEnv

# Proprioception as robomimic's low-dimensional observation has it: end-effector position,
# quaternion (x, y, z, w) and the two gripper finger joints.
PROPRIO_KEYS = (("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("robot0_gripper_qpos", 2))

MODEL_SEED = 0
# What robosuite's own offscreen renderer shows: visual meshes (group 1) and group 2, not the
# collision geoms (group 0) that overlap them.
VISIBLE_GEOM_GROUPS = (1, 2)


@dataclass(frozen=True)
class RobosuiteTask:
    env_name: str
    object_keys: tuple[tuple[str, int], ...]  # robosuite observation keys of the task's objects, and their sizes

    @property
    def state_keys(self) -> tuple[tuple[str, int], ...]:
        return PROPRIO_KEYS + self.object_keys


TASKS = {
    "lift": RobosuiteTask("Lift", (("cube_pos", 3), ("cube_quat", 4))),
    "stack": RobosuiteTask("Stack", (("cubeA_pos", 3), ("cubeA_quat", 4), ("cubeB_pos", 3), ("cubeB_quat", 4))),
    "pick-place-can": RobosuiteTask("PickPlaceCan", (("Can_pos", 3), ("Can_quat", 4))),
    "door": RobosuiteTask("Door", (("door_pos", 3), ("handle_pos", 3), ("hinge_qpos", 1), ("handle_qpos", 1))),
}


def state_view(task: str, state: np.ndarray) -> dict[str, np.ndarray]:
    """The named parts of a task's `state` vector (what scripted experts read)."""
    parts, start = {}, 0
    for key, size in TASKS[task].state_keys:
        parts[key] = state[start:start + size]
        start += size
    return parts


def _errors_only(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


def import_robosuite():
    gl.ensure_backend()
    try:
        # robosuite logs, at import and on every env, a private-macro-file hint, optional robots it
        # lacks and each controller file it loads; its logger resets its own level at import, so a
        # filter (which it keeps) passes errors only.
        logging.getLogger("robosuite_logs").addFilter(_errors_only)
        import robosuite
    except ImportError as exc:
        raise HarnessError(
            f"robosuite is not installed ({exc}); install it with: pip install -e '.[robosuite]'") from exc
    except Exception as exc:  # MuJoCo raises a plain RuntimeError/AttributeError for a bad GL backend
        raise HarnessError(
            f"MuJoCo failed to load with MUJOCO_GL={gl.ensure_backend()} ({exc}); run `harness doctor`") from exc
    return robosuite


@dataclass(frozen=True)
class RobosuiteOptions:
    robot: str  # e.g. Panda
    controller: str  # the arm controller the robot's default composite controller must use (OSC_POSE)
    control_freq: int  # Hz


class RobosuiteEnv(MujocoSuiteEnv):
    action_dim = 7

    def __init__(self, task: str, config: SuiteConfig, *, render: bool, image_size: tuple[int, int], camera: str):
        robosuite = import_robosuite()
        from robosuite.controllers import load_composite_controller_config

        options = read_simulator_options(config, RobosuiteOptions)
        self._spec = TASKS[task]
        controller = load_composite_controller_config(robot=options.robot)
        arm = next(iter(controller["body_parts"].values()))
        if arm["type"] != options.controller:
            raise HarnessError(f"robosuite's default {options.robot} arm controller is {arm['type']}, "
                               f"not the suite's {options.controller}")
        self._env = robosuite.make(
            self._spec.env_name, robots=options.robot, controller_configs=controller,
            has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False, use_object_obs=True,
            control_freq=options.control_freq, reward_shaping=True,  # dense reward: what RL experts learn from
            # Our rollout loop owns the episode cap; robosuite's own horizon never ends an episode.
            horizon=10 * config.max_episode_steps, ignore_done=True, hard_reset=False,
            # robosuite draws object sizes (Lift's cube: 2.0-2.2 cm) from env.rng when it builds the
            # model: a fixed seed makes that model the same in every process.
            seed=MODEL_SEED)
        self._init_mujoco(self._env.sim.model._model, self._env.sim.data._data, config, task, render=render,
                          camera=camera, image_size=image_size, visible_geom_groups=VISIBLE_GEOM_GROUPS)

    @property
    def robosuite_env(self):
        """The wrapped robosuite environment (for replaying recorded simulator states)."""
        return self._env

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        # In place: the placement samplers hold a reference to this same generator.
        self._env.rng.bit_generator.state = np.random.default_rng(int(seed)).bit_generator.state
        return self._observe(self._env.reset())

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        observation, reward, _, info = self._env.step(action)
        success = bool(self._env._check_success())
        return self._observe(observation), success, {**info, "reward": float(reward), "success": success}

    def observe_current(self) -> dict[str, np.ndarray]:
        """The observation of the simulator's current state (after a recorded state was set)."""
        self._env.sim.forward()
        return self._observe(self._env._get_observations(force_update=True))

    def _observe(self, observation: dict[str, Any]) -> dict[str, np.ndarray]:
        def vector(keys):
            return np.concatenate([np.atleast_1d(np.asarray(observation[key], dtype=np.float64)) for key, _ in keys])

        return self._with_frame({"state": vector(self._spec.state_keys),
                                 "proprio": vector(PROPRIO_KEYS).astype(np.float32)})


class RobosuiteSuite(Suite):
    """robosuite 1.5 (MuJoCo), Panda with OSC_POSE: Lift, Stack, PickPlaceCan, Door; RGB-D."""

    config_name = "robosuite"
    env_type = RobosuiteEnv
    options_type = RobosuiteOptions

    def __init__(self, config: SuiteConfig | None = None):
        super().__init__(config)
        self.check_simulator_has(TASKS, "robosuite environment")

    def versions(self) -> dict[str, str]:
        return {pkg: version(pkg) for pkg in ("robosuite", "mujoco")}

    def unavailable(self) -> str | None:
        try:
            import_robosuite()
        except HarnessError as exc:
            return str(exc)
        return None
