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


def run_episode(env: SuiteEnv, act: Actor, seed: int, *, record: tuple[str, ...] = (),
                max_steps: int | None = None) -> Episode:
    """Reset with `seed`, act until the first success or the step cap; under the env's "final"
    success rule, act to the cap and take the last step's success.

    Recorded frames pair each observation with the action taken in it (obs_t, a_t); the
    observation after the final action is not recorded.
    """
    max_steps = max_steps or env.max_episode_steps
    obs = env.reset(seed)
    episode = Episode(seed=seed, success=False, length=0, frames={key: [] for key in (*record, "action")}
                      if record else {})
    for _ in range(max_steps):
        action = np.asarray(act(obs), dtype=np.float32)
        if record:
            for key in record:
                episode.frames[key].append(obs[key])
            episode.frames["action"].append(action)
        obs, success, _ = env.step(action)
        episode.length += 1
        episode.success = success
        if success and env.success_rule == "first":
            break
    return episode
