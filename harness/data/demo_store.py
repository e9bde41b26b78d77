"""Demonstration datasets in zarr, in diffusion_policy's ReplayBuffer layout.

    data/rgb      (T, H, W, 3) uint8, one chunk per frame
    data/depth    (T, H, W)    uint16 millimetres (0 = no return), one chunk per frame
    data/proprio  (T, P)       float32
    data/state    (T, S)       float32
    data/action   (T, A)       float32
    data/point_cloud_<variant>  (T, P, 3) float32 world-frame points, one chunk per frame (if the suite has them)
    meta/episode_ends  (E,)    int64, exclusive end index of each episode in the time axis
    meta/episode_seeds (E,)    int64, the seed each episode was reset with

Attributes carry provenance (suite, task, versions, expert, seeds, camera, code SHA) and
``content_hash``: SHA-256 over every episode's seed and arrays, so the same seed gives the same hash
whatever machine, time or code revision wrote it. A dataset is written into a temporary folder and
renamed into place only when complete, so a crash never leaves a half dataset under the real name.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import HOST
from harness.errors import HarnessError

FORMAT = "h3dp-bench/demo-v1"
DEPTH_SCALE = 1000.0  # stored units per metre (uint16 millimetres: 1 mm steps up to 65.5 m)

# key -> stored dtype; per-frame keys (images, point clouds) get one chunk per frame for lazy reads.
STORED_DTYPES = {"rgb": "uint8", "depth": "uint16", "proprio": "float32", "state": "float32",
                 "action": "float32"}
POINT_CLOUD_PREFIX = "point_cloud_"
LOWDIM_CHUNK = 4096


def stored_dtype(key: str) -> str:
    if key.startswith(POINT_CLOUD_PREFIX):
        return "float32"
    if key not in STORED_DTYPES:
        raise ValueError(f"no storage rule for key {key!r}")
    return STORED_DTYPES[key]


def is_per_frame(key: str) -> bool:
    return key in ("rgb", "depth") or key.startswith(POINT_CLOUD_PREFIX)


def _to_stored(key: str, values: np.ndarray) -> np.ndarray:
    if key == "depth":
        millimetres = np.round(np.asarray(values, dtype=np.float64) * DEPTH_SCALE)
        return np.clip(millimetres, 0, np.iinfo(np.uint16).max).astype(np.uint16)
    return np.ascontiguousarray(values, dtype=stored_dtype(key))


def _hash_episode(hasher: Any, seed: int, episode: dict[str, np.ndarray]) -> None:
    hasher.update(f"episode seed={seed}\n".encode())
    for key in sorted(episode):
        arr = np.ascontiguousarray(episode[key])
        hasher.update(f"{key} {arr.dtype.str} {arr.shape}\n".encode())
        hasher.update(arr.tobytes())


def is_demo_store(path: Path) -> bool:
    """True for a folder that is recognisably one of our demo stores (zarr v3 metadata whose
    attributes name this format): the only thing `--overwrite` may replace."""
    try:
        meta = json.loads((Path(path) / "zarr.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and (meta.get("attributes") or {}).get("format") == FORMAT


def check_output_dir(out: Path, overwrite: bool) -> None:
    """Refuse to write over existing work unless asked to, and never over anything but a demo store."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise HarnessError(f"output {out} exists and is not a directory")
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise HarnessError(f"output {out} exists and is not empty; pass --overwrite to replace it")
        if not is_demo_store(out):
            raise HarnessError(f"output {out} is not a demo store; --overwrite replaces only a dataset, "
                               "never another folder")
    parent = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    if not parent.is_dir():
        raise HarnessError(f"output {out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise HarnessError(f"output {out}: {parent} is not writable")


class DemoWriter:
    """Appends episodes to a temporary zarr group; `commit()` renames it into place."""

    def __init__(self, out: Path, attrs: dict[str, Any], overwrite: bool = False):
        import zarr

        self.out = Path(out)
        check_output_dir(self.out, overwrite)
        self.overwrite = overwrite
        self.out.parent.mkdir(parents=True, exist_ok=True)
        # A name `remove_stale_temps` recognises once this process is dead.
        self.tmp = self.out.parent / f".{self.out.name}.{HOST}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        self.root = zarr.open_group(str(self.tmp), mode="w")
        self.root.attrs.update({"format": FORMAT, "depth_scale": DEPTH_SCALE, **attrs})
        self.data = self.root.require_group("data")
        self._arrays: dict[str, Any] = {}
        self._episode_ends: list[int] = []
        self._seeds: list[int] = []
        self._hasher = hashlib.sha256()

    def _array_for(self, key: str, sample: np.ndarray) -> Any:
        if key not in self._arrays:
            frame_shape = tuple(sample.shape[1:])
            chunks = (1, *frame_shape) if is_per_frame(key) else (LOWDIM_CHUNK, *frame_shape)
            self._arrays[key] = self.data.create_array(
                key, shape=(0, *frame_shape), chunks=chunks, dtype=stored_dtype(key))
        return self._arrays[key]

    def add_episode(self, episode: dict[str, np.ndarray], seed: int) -> None:
        """episode: key -> (T, ...) arrays, all of one length T, in suite units (depth in metres)."""
        lengths = {key: len(v) for key, v in episode.items()}
        if len(set(lengths.values())) != 1 or 0 in lengths.values():
            raise ValueError(f"episode arrays must share one non-zero length, got {lengths}")
        if self._arrays and set(episode) != set(self._arrays):
            raise ValueError(f"episode keys {sorted(episode)} differ from {sorted(self._arrays)}")
        stored = {key: _to_stored(key, values) for key, values in episode.items()}
        for key, values in stored.items():
            self._array_for(key, values).append(values, axis=0)
        _hash_episode(self._hasher, seed, stored)
        previous_end = self._episode_ends[-1] if self._episode_ends else 0
        self._episode_ends.append(previous_end + next(iter(lengths.values())))
        self._seeds.append(int(seed))

    @property
    def n_episodes(self) -> int:
        return len(self._episode_ends)

    @property
    def n_frames(self) -> int:
        return self._episode_ends[-1] if self._episode_ends else 0

    def commit(self, extra_attrs: dict[str, Any] | None = None) -> str:
        if not self._episode_ends:
            raise HarnessError("no episodes to write")
        meta = self.root.require_group("meta")
        meta.create_array("episode_ends", data=np.asarray(self._episode_ends, dtype=np.int64))
        meta.create_array("episode_seeds", data=np.asarray(self._seeds, dtype=np.int64))
        content_hash = self._hasher.hexdigest()
        self.root.attrs.update({**(extra_attrs or {}), "content_hash": content_hash,
                                "n_episodes": self.n_episodes, "n_frames": self._episode_ends[-1]})
        if self.out.exists() and not self.overwrite:
            # Another process finished the same store meanwhile: keep the finished one.
            raise HarnessError(f"output {self.out} appeared while collecting (another process?); "
                               "kept it; pass --overwrite to replace it")
        if self.out.exists():
            check_output_dir(self.out, overwrite=True)
            # Move the old copy aside until the new one is in place.
            old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
            os.replace(self.out, old)
            os.replace(self.tmp, self.out)
            shutil.rmtree(old)
        else:
            os.replace(self.tmp, self.out)
        return content_hash

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None or self.tmp.exists():
            self.abort()


class DemoDataset:
    """Read-only view of a demo store; arrays stay on disk and are read per window."""

    REQUIRED = ("action",)

    def __init__(self, path: str | Path):
        import zarr

        self.path = Path(path)
        if not self.path.exists():
            raise HarnessError(f"dataset {self.path} does not exist; create it with `harness collect`")
        try:
            self.root = zarr.open_group(str(self.path), mode="r")
            attrs = dict(self.root.attrs)
            if attrs.get("format") != FORMAT:
                raise HarnessError(f"dataset {self.path} is not an {FORMAT} store (format={attrs.get('format')!r})")
            self.episode_ends = np.asarray(self.root["meta/episode_ends"][:], dtype=np.int64)
            self.episode_seeds = np.asarray(self.root["meta/episode_seeds"][:], dtype=np.int64)
            data = self.root["data"]
            self.arrays = {key: data[key] for key in data.array_keys()}
        except HarnessError:
            raise
        except Exception as exc:
            raise HarnessError(
                f"dataset {self.path} is corrupt or incomplete ({exc.__class__.__name__}: {exc})") from exc
        self.attrs = attrs
        missing = [k for k in self.REQUIRED if k not in self.arrays]
        if missing:
            raise HarnessError(f"dataset {self.path} is corrupt: missing data/{', data/'.join(missing)}")
        n_frames = int(self.episode_ends[-1]) if len(self.episode_ends) else 0
        if n_frames == 0 or np.any(np.diff(self.episode_ends) <= 0) or self.episode_ends[0] <= 0:
            raise HarnessError(f"dataset {self.path} is corrupt: bad meta/episode_ends")
        for key, arr in self.arrays.items():
            if arr.shape[0] != n_frames:
                raise HarnessError(
                    f"dataset {self.path} is corrupt: data/{key} has {arr.shape[0]} frames, episodes end at {n_frames}")
        if len(self.episode_seeds) != len(self.episode_ends):
            raise HarnessError(f"dataset {self.path} is corrupt: episode_seeds and episode_ends disagree")

    @property
    def content_hash(self) -> str:
        return str(self.attrs["content_hash"])

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def n_frames(self) -> int:
        return int(self.episode_ends[-1])

    def keys(self) -> list[str]:
        return sorted(self.arrays)

    def episode_bounds(self, index: int) -> tuple[int, int]:
        start = int(self.episode_ends[index - 1]) if index > 0 else 0
        return start, int(self.episode_ends[index])

    def read(self, key: str, start: int, stop: int) -> np.ndarray:
        """Frames [start, stop) of one key, in suite units (depth in metres, float32)."""
        values = self.read_stored(key, start, stop)
        if key == "depth":
            return values.astype(np.float32) / np.float32(self.attrs.get("depth_scale", DEPTH_SCALE))
        return values

    def read_stored(self, key: str, start: int, stop: int) -> np.ndarray:
        """Frames [start, stop) of one key as stored (depth in uint16 millimetres)."""
        if key not in self.arrays:
            raise HarnessError(f"dataset {self.path} has no data/{key}; it has {', '.join(self.keys())}")
        try:
            return np.asarray(self.arrays[key][start:stop])
        except Exception as exc:
            _finish_pending_reads()
            raise HarnessError(f"dataset {self.path} is corrupt: cannot read data/{key} "
                               f"[{start}:{stop}] ({exc.__class__.__name__})") from exc

    def stored_bytes(self) -> int:
        return sum(int(np.prod(arr.shape)) * np.dtype(arr.dtype).itemsize for arr in self.arrays.values())

    def load_into_memory(self, max_bytes: int) -> bool:
        """Decode every array into RAM when the whole store fits in `max_bytes`; otherwise keep
        reading windows lazily from disk (so a dataset larger than RAM still trains)."""
        if self.stored_bytes() > max_bytes:
            return False
        self.arrays = {key: self.read_stored(key, 0, self.n_frames) for key in self.arrays}
        return True

    def verify(self) -> str:
        """Recompute the content hash from the stored arrays; raise if it differs."""
        hasher = hashlib.sha256()
        for index, seed in enumerate(self.episode_seeds):
            start, stop = self.episode_bounds(index)
            _hash_episode(hasher, int(seed), {k: self.read_stored(k, start, stop) for k in self.arrays})
        digest = hasher.hexdigest()
        if digest != self.content_hash:
            raise HarnessError(f"dataset {self.path} is corrupt: content hash {digest[:12]}… "
                               f"does not match the recorded {self.content_hash[:12]}…")
        return digest


def _finish_pending_reads() -> None:
    """After a failed read, let zarr's I/O loop finish the sibling chunk reads the failure left
    running: the process then exits with its one error line, not with hundreds of asyncio
    "Task was destroyed but it is pending!" lines at interpreter shutdown."""
    import asyncio
    import contextlib

    from zarr.core.sync import sync

    async def drain():
        others = [task for task in asyncio.all_tasks() if task is not asyncio.current_task()]
        await asyncio.gather(*others, return_exceptions=True)

    # Best effort: whatever happens here must not replace the read's own error, raised next.
    with contextlib.suppress(Exception):
        sync(drain(), timeout=30)
