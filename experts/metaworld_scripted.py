"""Meta-World's own scripted policies (`metaworld.policies`), one per v3 task."""

from __future__ import annotations

import warnings

import numpy as np

from harness.errors import HarnessError
from harness.suites.metaworld import import_metaworld


class MetaWorldScriptedExpert:
    """Meta-World's scripted policy for the task (acts on the simulator state)."""

    suites = ("metaworld",)
    kind = "scripted"

    def __init__(self, task: str):
        import_metaworld()  # one clear error for a missing simulator or a broken GL backend
        from metaworld.policies import ENV_POLICY_MAP

        key = f"{task}-v3"
        if key not in ENV_POLICY_MAP:
            raise HarnessError(f"Meta-World has no scripted policy for {task!r}")
        self._policy = ENV_POLICY_MAP[key]()

    def reset(self, seed: int | None = None) -> None:  # seed: unused, the expert reacts to observations
        """Scripted policies are stateless: each action is a function of the current state."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        with warnings.catch_warnings():
            # Meta-World warns on every call that its gains may saturate; we clip, as the env does.
            warnings.simplefilter("ignore", UserWarning)
            return np.clip(self._policy.get_action(obs["state"]), -1.0, 1.0).astype(np.float32)
