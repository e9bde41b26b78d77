"""Demo store: layout, content hash, corruption and overwrite handling (no simulator needed)."""

import numpy as np
import pytest

from harness.data.demo_store import DemoDataset, DemoWriter
from harness.errors import HarnessError


def make_episode(length, offset=0.0, image=8):
    t = np.arange(length, dtype=np.float32)[:, None] + offset
    rng = np.random.default_rng(int(offset * 10) + length)
    return {
        "rgb": rng.integers(0, 255, (length, image, image, 3), dtype=np.uint8),
        "depth": np.full((length, image, image), 1.2345, dtype=np.float32) + t[:, :, None] / 100,
        "proprio": np.repeat(t, 4, axis=1),
        "action": np.repeat(t, 4, axis=1) * 0.1,
    }


def write(path, episodes, overwrite=False, seeds=None):
    with DemoWriter(path, {"suite": "test"}, overwrite=overwrite) as writer:
        for i, episode in enumerate(episodes):
            writer.add_episode(episode, seed=seeds[i] if seeds else i)
        return writer.commit()


def test_round_trip_layout_and_depth_in_millimetres(tmp_path):
    episodes = [make_episode(5), make_episode(3, offset=10)]
    digest = write(tmp_path / "d.zarr", episodes)
    ds = DemoDataset(tmp_path / "d.zarr")
    assert ds.n_episodes == 2 and ds.n_frames == 8
    np.testing.assert_array_equal(ds.episode_ends, [5, 8])
    assert ds.arrays["depth"].dtype == np.uint16
    assert ds.arrays["rgb"].chunks == (1, 8, 8, 3)
    np.testing.assert_allclose(ds.read("depth", 0, 5), episodes[0]["depth"], atol=0.0005)
    np.testing.assert_array_equal(ds.read("rgb", 5, 8), episodes[1]["rgb"])
    assert ds.read_stored("depth", 0, 1)[0, 0, 0] == 1235  # millimetres
    assert ds.content_hash == digest == ds.verify()


def test_hash_depends_on_content_and_seed_only(tmp_path):
    episodes = [make_episode(4), make_episode(6, offset=3)]
    a = write(tmp_path / "a.zarr", episodes)
    b = write(tmp_path / "b.zarr", episodes)
    assert a == b
    changed = [make_episode(4), make_episode(6, offset=3)]
    changed[1]["action"][2, 0] += 1e-3
    assert write(tmp_path / "c.zarr", changed) != a
    assert write(tmp_path / "d.zarr", episodes, seeds=[0, 7]) != a


def test_refuses_to_overwrite_and_keeps_old_data(tmp_path):
    path = tmp_path / "d.zarr"
    digest = write(path, [make_episode(4)])
    with pytest.raises(HarnessError, match="not empty; pass --overwrite"):
        write(path, [make_episode(5)])
    assert DemoDataset(path).content_hash == digest
    new_digest = write(path, [make_episode(5)], overwrite=True)
    assert DemoDataset(path).content_hash == new_digest != digest
    assert [p.name for p in tmp_path.iterdir()] == ["d.zarr"]  # no temporary folders left


def test_crash_mid_write_leaves_nothing_and_old_copy_intact(tmp_path):
    path = tmp_path / "d.zarr"
    digest = write(path, [make_episode(4)])
    with pytest.raises(RuntimeError):
        with DemoWriter(path, {}, overwrite=True) as writer:
            writer.add_episode(make_episode(3), seed=0)
            raise RuntimeError("simulated crash")
    assert DemoDataset(path).content_hash == digest
    assert [p.name for p in tmp_path.iterdir()] == ["d.zarr"]


def test_missing_dataset_is_a_clear_error(tmp_path):
    with pytest.raises(HarnessError, match="does not exist"):
        DemoDataset(tmp_path / "nope.zarr")


def test_not_a_dataset(tmp_path):
    (tmp_path / "x").mkdir()
    with pytest.raises(HarnessError, match="corrupt or incomplete|not an"):
        DemoDataset(tmp_path / "x")


def test_truncated_array_is_detected(tmp_path):
    path = tmp_path / "d.zarr"
    write(path, [make_episode(4), make_episode(4)])
    import zarr

    # Claim more frames than the data arrays hold.

    zarr.open_array(str(path / "meta" / "episode_ends"), mode="r+")[:] = [4, 9]
    with pytest.raises(HarnessError, match="corrupt"):
        DemoDataset(path)


def test_bit_flip_in_a_chunk_fails_verification(tmp_path):
    path = tmp_path / "d.zarr"
    write(path, [make_episode(4)])
    import zarr

    arr = zarr.open_array(str(path / "data" / "action"), mode="r+")
    values = arr[:]
    values[1, 1] += 0.5
    arr[:] = values
    ds = DemoDataset(path)
    with pytest.raises(HarnessError, match="content hash"):
        ds.verify()


def test_garbled_chunk_is_a_clear_error(tmp_path):
    path = tmp_path / "d.zarr"
    write(path, [make_episode(4)])
    chunk = next((path / "data" / "rgb" / "c").rglob("*"))
    # Replace one chunk file with garbage bytes: the codec must fail, reported as corruption.
    while chunk.is_dir():
        chunk = next(chunk.iterdir())
    chunk.write_bytes(b"not a zstd frame")
    ds = DemoDataset(path)
    with pytest.raises(HarnessError, match="corrupt"):
        ds.read("rgb", 0, 4)


def test_inconsistent_episode_is_rejected(tmp_path):
    episode = make_episode(4)
    episode["action"] = episode["action"][:3]
    with DemoWriter(tmp_path / "d.zarr", {}) as writer, pytest.raises(ValueError, match="share one"):
        writer.add_episode(episode, seed=0)
    assert not (tmp_path / "d.zarr").exists()
