"""`harness import-robomimic`: robomimic HDF5 demonstrations replayed to RGB-D into our demo store.

robomimic's layout: ``data`` (attribute ``env_args``, JSON with ``env_name``) holds ``demo_N`` groups,
each with ``actions`` (T, 7), ``states`` (T, 1 + nq + nv: MuJoCo time, qpos, qvel, the state before
each action) and the attribute ``model_file`` (the MJCF it was recorded in). As robomimic's own
``dataset_states_to_obs`` does, every frame is rendered from its recorded state (set, then forward),
not by re-simulating the actions, so contact noise cannot make a replay drift from the demonstration.

States are set on our suite's own model, so a file must come from the same robosuite model (same
nq and nv); a file recorded with another robosuite version or robot is refused with one line.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from harness import provenance
from harness.budgets import native_image_size
from harness.data.collect import outcome_attrs, store_attrs
from harness.data.demo_store import DemoWriter, check_output_dir
from harness.errors import HarnessError
from harness.suites.base import Suite


@dataclass
class ImportResult:
    out: Path
    task: str
    demos: int
    successes: int
    frames: int
    content_hash: str
    seconds: float


def _demo_names(data) -> list[str]:
    names = [name for name in data if name.startswith("demo_")]
    return sorted(names, key=lambda name: int(name.split("_", 1)[1]))


def read_env_name(path: Path) -> str:
    import h5py

    with h5py.File(path, "r") as file:
        if "data" not in file or "env_args" not in file["data"].attrs:
            raise HarnessError(f"{path}: not a robomimic dataset (no data group with env_args)")
        return str(json.loads(file["data"].attrs["env_args"])["env_name"])


def import_robomimic(suite: Suite, path: Path, out: Path, *, overwrite: bool = False,
                     image_size: tuple[int, int] | None = None, camera: str | None = None,
                     max_demos: int | None = None, progress: bool = True) -> ImportResult:
    from harness.suites.robosuite import TASKS

    try:
        import h5py
    except ImportError as exc:
        raise HarnessError("h5py is not installed; install it with: pip install -e '.[robosuite]'") from exc
    path = Path(path)
    if not path.is_file():
        raise HarnessError(f"{path}: no such file")
    env_name = read_env_name(path)
    task = next((name for name, spec in TASKS.items() if spec.env_name == env_name), None)
    if task is None:
        raise HarnessError(f"{path}: robomimic env {env_name!r} is not a task of suite {suite.name}; "
                           f"known: {', '.join(spec.env_name for spec in TASKS.values())}")
    check_output_dir(out, overwrite)  # fail before any simulator work
    started = time.perf_counter()
    image_size = tuple(image_size or native_image_size(suite.name))
    env = suite.make_env(task, image_size=image_size, camera=camera)
    sim = env.robosuite_env.sim
    state_size = 1 + env.model.nq + env.model.nv
    attrs = store_attrs(suite, task, env, image_size, expert="robomimic-import", expert_kind="imported",
                        source_file=str(path.resolve()), source_sha256=provenance.file_sha256(path),
                        episode_seed_scheme="the demo's index in the file (layouts come from its recorded states)")
    successes = 0
    try:
        with h5py.File(path, "r") as file, DemoWriter(out, attrs, overwrite=overwrite) as writer:
            names = _demo_names(file["data"])[:max_demos]
            if not names:
                raise HarnessError(f"{path}: no demo_N groups under data")
            for name in tqdm(names, desc=f"import {task}", unit="demo", disable=not progress):
                demo = file["data"][name]
                states, actions = np.asarray(demo["states"]), np.asarray(demo["actions"], dtype=np.float32)
                if states.ndim != 2 or states.shape[1] != state_size:
                    raise HarnessError(
                        f"{path}: {name} states have {states.shape[1:]} values per step; our {task} model has "
                        f"1 + nq + nv = {state_size} (the file was recorded with another robosuite model)")
                if actions.shape != (len(states), env.action_dim):
                    raise HarnessError(f"{path}: {name} actions are {actions.shape}, expected "
                                       f"({len(states)}, {env.action_dim})")
                # A reset first, as robomimic's `reset_to` does: robosuite's per-episode set-up (its
                # controller, its visualisation sites hidden) before the recorded states are set.
                index = int(name.split("_", 1)[1])
                env.reset(index)
                frames: dict[str, list[np.ndarray]] = {key: [] for key in env.observation_keys}
                for state in states:
                    sim.set_state_from_flattened(state)
                    obs = env.observe_current()
                    for key in frames:
                        frames[key].append(obs[key])
                # The outcome of the last action: step it from the last recorded state.
                _, success, _ = env.step(actions[-1])
                successes += int(success)
                writer.add_episode({**{key: np.stack(values) for key, values in frames.items()},
                                    "action": actions}, index)
            content_hash = writer.commit(outcome_attrs(env, successes, len(names)))
            frames_total = writer.n_frames
    finally:
        env.close()
    return ImportResult(out, task, len(names), successes, frames_total, content_hash,
                        time.perf_counter() - started)
