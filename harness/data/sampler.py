"""Training windows over a demo store, and normalisation statistics.

A window at time t holds T_o observations and T_p actions that start at the same step (the
diffusion_policy convention: the policy predicts actions for its observed steps too and executes
from index T_o - 1). Windows may start up to T_o - 1 steps before an episode and end up to
T_a - 1 steps after it; the missing frames repeat the episode's first or last frame, so the policy
sees the start of every episode and learns to stop at its end.
"""

from __future__ import annotations

import numpy as np

from harness.budgets import WindowSpec
from harness.data.demo_store import POINT_CLOUD_PREFIX, DemoDataset
from harness.errors import HarnessError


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


IMAGE_STAT_FRAMES = 200
IMAGE_STAT_SAMPLE = 200_000


def compute_stats(dataset: DemoDataset, stats_keys: tuple[str, ...], pixel_sample_keys: tuple[str, ...] = (),
                  seed: int = 0) -> dict[str, dict[str, np.ndarray]]:
    """Per-dimension min/max/mean/std of low-dimensional keys over all frames (of point clouds per
    coordinate over every point of every frame, as DP3 fits them), and for image keys a seeded random
    `sample` of pixel values from up to 200 evenly spaced frames (what a policy's `DataRequest` asks for)."""
    stats: dict[str, dict[str, np.ndarray]] = {}
    for key in stats_keys:
        if key not in dataset.arrays:
            continue
        values = dataset.read(key, 0, dataset.n_frames).astype(np.float64)
        if key.startswith(POINT_CLOUD_PREFIX):
            values = values.reshape(-1, values.shape[-1])
        elif values.ndim > 2:
            raise HarnessError(f"statistics of {key!r}: an image key; request a pixel sample instead")
        stats[key] = {"min": values.min(0), "max": values.max(0), "mean": values.mean(0), "std": values.std(0)}
    for key in pixel_sample_keys:
        frames = np.linspace(0, dataset.n_frames - 1, min(IMAGE_STAT_FRAMES, dataset.n_frames)).astype(int)
        pixels = np.concatenate([dataset.read(key, int(i), int(i) + 1).ravel() for i in frames])
        rng = np.random.default_rng(seed)
        stats.setdefault(key, {})["sample"] = rng.choice(pixels, min(IMAGE_STAT_SAMPLE, pixels.size), replace=False)
    return stats
