"""Window sampler: the padding at episode boundaries is pinned exactly."""

import numpy as np
import pytest

from harness.budgets import WindowSpec
from harness.data.demo_store import DemoDataset, DemoWriter
from harness.data.sampler import WindowSampler, compute_stats
from harness.errors import HarnessError


@pytest.fixture()
def dataset(tmp_path):
    # Two episodes whose every value is its global frame index: windows read back as index lists.
    with DemoWriter(tmp_path / "d.zarr", {}) as writer:
        for start, length in ((0, 5), (5, 3)):
            t = np.arange(start, start + length, dtype=np.float32)[:, None]
            writer.add_episode({"proprio": t, "action": t * 10,
                                "depth": np.ones((length, 4, 4), np.float32) * (1 + t[:, :, None] / 1000)},
                               seed=start)
        writer.commit()
    return DemoDataset(tmp_path / "d.zarr")


def windows(sampler):
    return [(sampler[i]["proprio"][:, 0].astype(int).tolist(), (sampler[i]["action"][:, 0] / 10).astype(int).tolist())
            for i in range(len(sampler))]


def test_windows_pad_by_edge_repetition(dataset):
    sampler = WindowSampler(dataset, WindowSpec(obs_horizon=2, action_horizon=2, pred_horizon=4), ("proprio",))
    got = windows(sampler)
    # Episode 0 = frames 0..4: starts from -1 (pad_before = T_o-1) to 5-4+1 = 2 (pad_after = T_a-1).
    assert got[:4] == [([0, 0], [0, 0, 1, 2]), ([0, 1], [0, 1, 2, 3]), ([1, 2], [1, 2, 3, 4]),
                       ([2, 3], [2, 3, 4, 4])]
    # Episode 1 = frames 5..7: never mixes in frames of episode 0.
    assert got[4:] == [([5, 5], [5, 5, 6, 7]), ([5, 6], [5, 6, 7, 7])]
    assert len(sampler) == 6


def test_long_horizon_pads_short_episode_both_ends(dataset):
    sampler = WindowSampler(dataset, WindowSpec(obs_horizon=3, action_horizon=4, pred_horizon=6), ("proprio",),
                            episodes=[1])
    got = windows(sampler)
    assert got[0] == ([5, 5, 5], [5, 5, 5, 6, 7, 7])
    assert got[-1][1][-1] == 7 and all(5 <= i <= 7 for _, a in got for i in a)


def test_depth_comes_back_in_metres(dataset):
    sampler = WindowSampler(dataset, WindowSpec(1, 1, 1), ("depth",))
    np.testing.assert_allclose(sampler[3]["depth"][0], 1.003, atol=1e-6)


def test_bad_horizons_and_missing_keys(dataset):
    with pytest.raises(HarnessError, match="exceeds"):
        WindowSpec(obs_horizon=2, action_horizon=8, pred_horizon=4)
    with pytest.raises(HarnessError, match="no data/rgb"):
        WindowSampler(dataset, WindowSpec(2, 2, 4), ("rgb",))


def test_stats_and_pixel_samples(dataset):
    stats = compute_stats(dataset, ("action",))
    assert stats["action"]["min"][0] == 0 and stats["action"]["max"][0] == 70
    np.testing.assert_allclose(stats["action"]["mean"][0], 35.0)
    assert "depth" not in stats  # only what the policy's DataRequest names
    sampled = compute_stats(dataset, ("action",), pixel_sample_keys=("depth",))["depth"]["sample"]
    assert sampled.size == 8 * 16 and 1.0 <= sampled.min() and sampled.max() <= 1.007
    with pytest.raises(HarnessError, match="an image key"):
        compute_stats(dataset, ("depth",))
