"""Reading demonstrations from HDF5 files that someone else wrote (`harness import-robomimic`,
`harness import-maniskill`): every array is checked for its kind, shape, length and finiteness, with
one HarnessError naming the file and the array, before anything is replayed or written.

Sizes are checked from an array's declared shape before a value is read: a chunked file of a few KB
may declare 10^8 steps, and reading it would allocate them all.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.errors import HarnessError

# A demonstration's steps and one array's values (a robomimic demo: ~1000 steps of 71 state values).
MAX_STEPS = 100_000
MAX_VALUES = 10_000_000
NUMBERS = "iuf"  # numpy dtype kinds an action or a simulator state may hold


def open_hdf5(path: Path):
    """The file, read-only, or one HarnessError when it is not HDF5."""
    try:
        import h5py
    except ImportError as exc:
        raise HarnessError("h5py is not installed; install it with: pip install -e '.[robosuite]'") from exc
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise HarnessError(f"{path}: not a readable HDF5 file ({exc})") from exc


def group_at(parent, key: str, where: str):
    """`parent[key]` when it is a group, else one HarnessError (`where` names the parent)."""
    import h5py

    node = parent.get(key)
    if node is None:
        raise HarnessError(f"{where}: no {key}")
    if not isinstance(node, h5py.Group):
        raise HarnessError(f"{where}/{key} is an array, not a group")
    return node


def array_at(parent, key: str, where: str, kinds: str = NUMBERS, min_steps: int = 1):
    """`parent[key]` when it is an array of numbers of at least `min_steps` steps (its first axis) and
    of a size that can be read, else one HarnessError. Nothing is read yet."""
    import h5py

    node = parent.get(key)
    name = f"{where}/{key}"
    if node is None:
        raise HarnessError(f"{where}: no {key}")
    if not isinstance(node, h5py.Dataset):
        raise HarnessError(f"{name} is a group, not an array")
    if node.dtype.kind not in kinds:
        raise HarnessError(f"{name} holds {node.dtype} values, not numbers")
    if node.shape is None or len(node.shape) < 1:
        raise HarnessError(f"{name} is a single value, not one per step")
    if node.shape[0] < min_steps:
        raise HarnessError(f"{name} has {node.shape[0]} steps; at least {min_steps} needed")
    if node.shape[0] > MAX_STEPS or node.size > MAX_VALUES:
        raise HarnessError(f"{name} declares shape {node.shape}: more than {MAX_STEPS:,} steps or "
                           f"{MAX_VALUES:,} values, not a demonstration")
    return node


def read_finite(node, where: str, dtype=None) -> np.ndarray:
    """An array checked by `array_at`, read (as `dtype`, if given), with every value finite: a NaN action
    would be trained on, and a float64 beyond float32's range becomes one when cast."""
    try:
        values = node[()]
    except (OSError, ValueError) as exc:  # a truncated or corrupt chunk
        raise HarnessError(f"{where}: cannot be read ({exc})") from exc
    if dtype is not None:
        with np.errstate(over="ignore"):
            values = values.astype(dtype)
    if values.dtype.kind == "f":
        finite = np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if not finite.all():
            raise HarnessError(f"{where}: step {int(np.argmin(finite))} holds values that are not finite "
                               "(NaN or infinite)")
    return values
