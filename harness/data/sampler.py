"""Training windows over a demo store, and normalisation statistics.

A window at time t holds T_o observations and T_p actions that start at the same step (the
diffusion_policy convention: the policy predicts actions for its observed steps too and executes
from index T_o - 1). Windows may start up to T_o - 1 steps before an episode and end up to
T_a - 1 steps after it; the missing frames repeat the episode's first or last frame, so the policy
sees the start of every episode and learns to stop at its end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.demo_store import DemoDataset
from harness.errors import HarnessError


@dataclass(frozen=True)
class WindowSpec:
    obs_horizon: int  # T_o
    action_horizon: int  # T_a
    pred_horizon: int  # T_p

    def __post_init__(self):
        if not (1 <= self.obs_horizon <= self.pred_horizon and 1 <= self.action_horizon):
            raise HarnessError(f"bad horizons T_o={self.obs_horizon}, T_a={self.action_horizon}, "
                               f"T_p={self.pred_horizon}: need 1 <= T_o <= T_p and T_a >= 1")
        if self.obs_horizon - 1 + self.action_horizon > self.pred_horizon:
            raise HarnessError(f"T_o - 1 + T_a = {self.obs_horizon - 1 + self.action_horizon} exceeds "
                               f"T_p = {self.pred_horizon}: executed actions must lie in the prediction")


class WindowSampler:
    """Indexable windows; reads only the frames of the window it is asked for."""

    def __init__(self, dataset: DemoDataset, spec: WindowSpec, obs_keys: tuple[str, ...],
                 action_key: str = "action", episodes: list[int] | None = None):
        self.dataset = dataset
        self.spec = spec
        self.obs_keys = tuple(obs_keys)
        self.action_key = action_key
        for key in (*self.obs_keys, action_key):
            if key not in dataset.arrays:
                raise HarnessError(f"dataset {dataset.path} has no data/{key} (needed by the policy); "
                                   f"it has {', '.join(dataset.keys())}")
        pad_before = spec.obs_horizon - 1
        pad_after = spec.action_horizon - 1
        windows = []
        for episode in episodes if episodes is not None else range(dataset.n_episodes):
            start, stop = dataset.episode_bounds(episode)
            first = start - pad_before
            last = stop - spec.pred_horizon + pad_after
            windows.extend((begin, start, stop) for begin in range(first, last + 1))
        if not windows:
            raise HarnessError(f"dataset {dataset.path}: no episode is long enough for T_p={spec.pred_horizon}")
        self.windows = np.asarray(windows, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.windows)

    def _read_padded(self, key: str, begin: int, length: int, start: int, stop: int) -> np.ndarray:
        lo, hi = max(begin, start), min(begin + length, stop)
        frames = self.dataset.read(key, lo, hi)
        # Edge repetition: positions outside the episode take its nearest frame.
        index = np.clip(np.arange(begin, begin + length), start, stop - 1) - lo
        return frames[index]

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        begin, start, stop = (int(x) for x in self.windows[i])
        sample = {key: self._read_padded(key, begin, self.spec.obs_horizon, start, stop)
                  for key in self.obs_keys}
        sample[self.action_key] = self._read_padded(self.action_key, begin, self.spec.pred_horizon, start, stop)
        return sample


def split_episodes(n_episodes: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """A seeded train/validation split of episode indices (validation may be empty)."""
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_val = int(round(n_episodes * val_fraction))
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


IMAGE_STAT_FRAMES = 200
IMAGE_STAT_SAMPLE = 200_000


def compute_stats(dataset: DemoDataset, keys: tuple[str, ...], seed: int = 0) -> dict[str, dict[str, np.ndarray]]:
    """Per-dimension min/max/mean/std of low-dimensional keys over all frames. Image keys (depth)
    get scalar statistics over up to 200 evenly spaced frames and a random `sample` of pixel values
    (for data-driven layerings such as H3DP's GMM variant)."""
    stats = {}
    for key in keys:
        if dataset.arrays[key].ndim > 2:
            frames = np.linspace(0, dataset.n_frames - 1, min(IMAGE_STAT_FRAMES, dataset.n_frames)).astype(int)
            pixels = np.concatenate([dataset.read(key, int(i), int(i) + 1).ravel() for i in frames])
            rng = np.random.default_rng(seed)
            stats[key] = {"min": pixels.min(), "max": pixels.max(), "mean": pixels.mean(), "std": pixels.std(),
                          "sample": rng.choice(pixels, min(IMAGE_STAT_SAMPLE, pixels.size), replace=False)}
            continue
        values = dataset.read(key, 0, dataset.n_frames).astype(np.float64)
        values = values.reshape(len(values), -1)
        stats[key] = {"min": values.min(0), "max": values.max(0), "mean": values.mean(0),
                      "std": values.std(0)}
    return stats
