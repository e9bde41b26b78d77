"""One episode of any actor (expert or policy) in any suite env: the loop every caller shares."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from harness.suites.base import SuiteEnv

Actor = Callable[[dict[str, np.ndarray]], np.ndarray]


@dataclass
class Episode:
    seed: int
    success: bool
    length: int
    frames: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {key: np.stack(values) for key, values in self.frames.items()}


class EpisodeInProgress:
    """One episode advanced a step at a time: reset with `seed`, then `step(action)` until `done`.
    `run_episode` drives one of these with an actor; a lockstep evaluator drives several side by
    side, so both share one definition of the step cap, the success rule and what is recorded.

    Recorded frames pair each observation with the action taken in it (obs_t, a_t); the
    observation after the final action is not recorded.
    """

    def __init__(self, env: SuiteEnv, seed: int, *, record: tuple[str, ...] = (), max_steps: int | None = None):
        self.env = env
        self.max_steps = max_steps or env.max_episode_steps
        self.record = record
        self.episode = Episode(seed=seed, success=False, length=0,
                               frames={key: [] for key in (*record, "action")} if record else {})
        self.obs = env.reset(seed)
        self.done = False

    def step(self, action: np.ndarray) -> None:
        action = np.asarray(action, dtype=np.float32)
        episode = self.episode
        if self.record:
            for key in self.record:
                episode.frames[key].append(self.obs[key])
            episode.frames["action"].append(action)
        self.obs, episode.success, _ = self.env.step(action)
        episode.length += 1
        self.done = episode.length >= self.max_steps or (episode.success and self.env.success_rule == "first")


def run_episode(env: SuiteEnv, act: Actor, seed: int, *, record: tuple[str, ...] = (),
                max_steps: int | None = None) -> Episode:
    """Reset with `seed`, act until the first success or the step cap; under the env's "final"
    success rule, act to the cap and take the last step's success."""
    running = EpisodeInProgress(env, seed, record=record, max_steps=max_steps)
    while not running.done:
        running.step(act(running.obs))
    return running.episode
