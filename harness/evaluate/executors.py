"""How predicted action chunks become per-step actions: synchronous or asynchronous inference, with
or without temporal ensembling.

A chunk predicted from the observation window ending at step s covers steps s .. s + T_p - T_o
(its first T_o - 1 actions belong to the past frames of the window).

- synchronous (the paper's evaluation): predict, then execute T_a actions, then predict again;
  the environment waits for every inference.
- asynchronous (Appendix D.1): a background thread keeps predicting from the newest observation
  while actions execute; a step waits only when no chunk covers it yet. Chunks then overlap.
- temporal ensembling (Appendix D.2, ACT's scheme): the action of step i is the average of every
  chunk's action for step i, weighted exp(-m * j) with j = 0 for the oldest chunk.

Asynchronous runs depend on timing (which observation the worker sees), so they are not
bit-reproducible; their initial states are the same evaluation seeds as always.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

import numpy as np

from harness.budgets import WindowSpec


@dataclass(frozen=True)
class Execution:
    asynchronous: bool = False
    temporal_ensemble: float | None = None  # m of ACT's weights exp(-m * j); None = newest chunk only

    def label(self) -> str:
        mode = "async" if self.asynchronous else "sync"
        return mode if self.temporal_ensemble is None else f"{mode}+te{self.temporal_ensemble:g}"


SYNC = Execution()


def predict_chunks(policy, windows: list[dict[str, np.ndarray]], device: str, obs_horizon: int) -> list[np.ndarray]:
    """One batched inference over observation windows -> each window's chunk from its newest frame
    on (the first T_o - 1 predicted actions belong to the window's past frames)."""
    import torch

    batch = {key: torch.from_numpy(np.stack([w[key] for w in windows])).to(device) for key in windows[0]}
    return [chunk[obs_horizon - 1:] for chunk in policy.predict_action(batch).cpu().numpy()]


class ChunkActor:
    """A per-step actor for `run_episode` around a chunk-predicting policy."""

    def __init__(self, policy, spec: WindowSpec, execution: Execution = SYNC, device: str = "cpu"):
        self.policy = policy
        self.device = device  # where the policy's weights live; observations go there
        obs_horizon = spec.obs_horizon
        self.obs_horizon, self.action_horizon = obs_horizon, spec.action_horizon
        self.coverage = spec.pred_horizon - obs_horizon + 1  # future steps one chunk predicts
        self.execution = execution
        self.history: collections.deque = collections.deque(maxlen=obs_horizon)
        self.chunks: list[tuple[int, np.ndarray]] = []  # (first step covered, its actions), oldest first
        self.step = 0
        self.inference_seconds: list[float] = []
        self._condition = threading.Condition()
        self._request: tuple[int, dict] | None = None
        self._worker: threading.Thread | None = None
        self._stop = False
        self._error: BaseException | None = None

    # --- inference --------------------------------------------------------------------------------
    def _predict(self, window: dict[str, np.ndarray]) -> np.ndarray:
        import time

        started = time.perf_counter()
        chunk = predict_chunks(self.policy, [window], self.device, self.obs_horizon)[0]
        self.inference_seconds.append(time.perf_counter() - started)
        return chunk

    def window(self) -> dict[str, np.ndarray]:
        """The observation window a chunk is predicted from (T_o frames, oldest first)."""
        return {key: np.stack([o[key] for o in self.history]) for key in self.policy.obs_keys}

    def _work(self) -> None:
        """Background loop: predict from the newest observation not predicted from yet."""
        served = -1
        while True:
            with self._condition:
                self._condition.wait_for(lambda last=served: self._stop or (self._request and self._request[0] > last))
                if self._stop:
                    return
                step, window = self._request
            try:
                chunk = self._predict(window)
            except BaseException as exc:  # surfaced in the acting thread
                with self._condition:
                    self._error = exc
                    self._condition.notify_all()
                return
            served = step
            with self._condition:
                self.chunks.append((step, chunk))
                self._condition.notify_all()

    # --- acting -------------------------------------------------------------------------------------
    def reset(self) -> None:
        self.close()
        self.history.clear()
        self.chunks, self.step, self._request, self._error, self._stop = [], 0, None, None, False
        self.policy.reset()

    def close(self) -> None:
        if self._worker is not None:
            with self._condition:
                self._stop = True
                self._condition.notify_all()
            self._worker.join()
            self._worker = None

    def _covering(self) -> list[tuple[int, np.ndarray]]:
        return [(start, chunk) for start, chunk in self.chunks if start <= self.step < start + self.coverage]

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self.observe(obs):
            self.add_chunk(self._predict(self.window()))
        elif self.execution.asynchronous:
            self._act_async()
        return self.next_action()

    # The synchronous step in three parts, so a lockstep evaluator can predict the chunks of several
    # episodes in one batch between `observe` and `next_action`.
    def observe(self, obs: dict[str, np.ndarray]) -> bool:
        """Take the step's observation; True when synchronous execution needs a new chunk now."""
        if not self.history:  # the first frame repeats, as the window sampler pads episode starts
            self.history.extend([obs] * self.obs_horizon)
        else:
            self.history.append(obs)
        return not self.execution.asynchronous and (
            not self.chunks or self.step >= self.chunks[-1][0] + self.action_horizon)

    def add_chunk(self, chunk: np.ndarray) -> None:
        """A chunk predicted from `window()` at this step (its future part, see `predict_chunks`)."""
        self.chunks.append((self.step, chunk))

    def next_action(self) -> np.ndarray:
        with self._condition:  # the worker appends chunks from its thread
            action = self._combine(self._covering())
            self.step += 1
            self.chunks = [(s, c) for s, c in self.chunks if s + self.coverage > self.step]
        return action

    def _act_async(self) -> None:
        with self._condition:
            self._request = (self.step, self.window())
            self._condition.notify_all()
            if self._worker is None:
                self._worker = threading.Thread(target=self._work, daemon=True)
                self._worker.start()
            self._condition.wait_for(lambda: self._error is not None or bool(self._covering()))
            if self._error is not None:
                raise self._error

    def _combine(self, covering: list[tuple[int, np.ndarray]]) -> np.ndarray:
        if self.execution.temporal_ensemble is None:
            start, chunk = covering[-1]
            return chunk[self.step - start]
        actions = np.stack([chunk[self.step - start] for start, chunk in covering])
        weights = np.exp(-self.execution.temporal_ensemble * np.arange(len(actions)))
        return (weights[:, None] * actions).sum(0) / weights.sum()
