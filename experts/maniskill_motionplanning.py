"""ManiSkill's own motion-planning solutions (mplib) as an expert.

A solution drives an environment itself: it resets it with a seed, plans grasps and screw motions on
the simulator's state and steps it to the end. To act through `act(obs)` like every other expert, the
expert runs the solution at `reset(seed)` in a twin environment of its own (no rendering, the same
task, controller and seed), records every action the solution steps it with, and then plays that
plan back in the suite's rendered environment. Both are CPU simulations of the same initial state,
so the replay retraces the planned motion; collection keeps only episodes that succeed in the
rendered environment. These are the motion-planned trajectories ManiSkill ships as its official
demonstrations for these tasks.
"""

from __future__ import annotations

import numpy as np

from harness.errors import HarnessError
from harness.suites.base import SuiteConfig, read_simulator_options
from harness.suites.maniskill import ManiSkillOptions, import_maniskill, task_specs

# ManiSkill environment -> the name of its solution in mani_skill.examples.motionplanning.panda.solutions
SOLUTIONS = {"PickCube-v1": "solvePickCube", "StackCube-v1": "solveStackCube",
             "PegInsertionSide-v1": "solvePegInsertionSide"}


class ManiSkillMotionPlanningExpert:
    """Plans each episode with ManiSkill's mplib solution in a twin env, then replays the plan."""

    suites = ("maniskill",)
    kind = "motion-planned"
    needs_suite_config = True  # the twin env is built as the suite's (task, controller, backends)

    def __init__(self, task: str, suite_config: SuiteConfig | None = None):
        config = suite_config or SuiteConfig.packaged("maniskill")
        specs = task_specs(config)
        if task not in specs or specs[task].env_id not in SOLUTIONS:
            known = sorted(t for t, s in specs.items() if s.env_id in SOLUTIONS)
            raise HarnessError(f"no ManiSkill motion-planning solution for {task!r}; known: {', '.join(known)}")
        spec = specs[task]
        gym = import_maniskill()
        from mani_skill.examples.motionplanning.panda import solutions

        options = read_simulator_options(config, ManiSkillOptions)
        self.task = task
        self._solve = getattr(solutions, SOLUTIONS[spec.env_id])
        self._twin = _RecordedActions(gym.make(
            spec.env_id, obs_mode="none", control_mode=options.control_mode, sim_backend=options.sim_backend,
            render_backend=options.render_backend, max_episode_steps=10 * spec.max_episode_steps))
        self._plan: list[np.ndarray] = []
        self._step = 0

    @classmethod
    def unavailable(cls, task: str) -> str | None:
        spec = task_specs(SuiteConfig.packaged("maniskill")).get(task)
        if spec is None or spec.env_id not in SOLUTIONS:
            return "ManiSkill ships no motion-planning solution for it"
        return None

    def reset(self, seed: int | None = None) -> None:
        if seed is None:
            raise HarnessError("the motion-planning expert plans each episode from its seed: reset(seed=...)")
        self._twin.actions.clear()
        self._solve(self._twin, seed=int(seed), debug=False, vis=False)
        self._plan = list(self._twin.actions)  # a failed plan leaves what it executed before failing
        self._step = 0

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if not self._plan:  # planning failed at once: hold the arm where it is, gripper open
            return np.concatenate([obs["proprio"][:7], [1.0]]).astype(np.float32)
        action = self._plan[min(self._step, len(self._plan) - 1)]  # after the plan: hold its last target
        self._step += 1
        return action

    def close(self) -> None:
        """Free the twin env (collection calls this when it is done with the expert)."""
        self._twin.close()


class _RecordedActions:
    """A ManiSkill env that keeps every action it is stepped with, and rebuilds its scene at every
    reset (as the suite's env does), so that a seed fixes everything a layout draws, the sizes of
    PegInsertionSide's peg and box included."""

    def __init__(self, env):
        self.env = env
        self.actions: list[np.ndarray] = []

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options={**(options or {}), "reconfigure": True})

    def step(self, action):
        self.actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
        return self.env.step(action)

    def __getattr__(self, name):  # everything else (close included) is the env's
        return getattr(self.env, name)
