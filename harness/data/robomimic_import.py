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
from harness.data.hdf5_input import array_at, open_hdf5, read_finite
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


def _demo_names(data, path: Path) -> list[str]:
    """The file's demo groups in index order; a `demo_*` entry that is not a group named demo_<N> is
    refused by name."""
    import h5py

    names = []
    for name in data:
        if not name.startswith("demo_"):
            continue
        if not (name[5:].isascii() and name[5:].isdigit()):
            raise HarnessError(f"{path}: data/{name} is not named demo_<N>")
        if not isinstance(data[name], h5py.Group):
            raise HarnessError(f"{path}: data/{name} is an array, not a demo group")
        names.append(name)
    return sorted(names, key=lambda name: int(name[5:]))


def read_env_name(path: Path) -> str:
    with open_hdf5(path) as file:
        data = file.get("data")
        if data is None or "env_args" not in data.attrs:
            raise HarnessError(f"{path}: not a robomimic dataset (no data group with env_args)")
        try:
            env_args = json.loads(data.attrs["env_args"])
        except (TypeError, ValueError) as exc:
            raise HarnessError(f"{path}: data's env_args is not JSON ({exc})") from exc
        if not isinstance(env_args, dict) or not isinstance(env_args.get("env_name"), str):
            raise HarnessError(f"{path}: data's env_args names no env_name")
        return env_args["env_name"]


def _check_demos(file, names: list[str], path: Path) -> None:
    """Every demo to import, before any simulator work: `states` and `actions` arrays of numbers, one
    state per action, every value finite (each is read once here, a bounded size)."""
    for name in names:
        where = f"{path}: data/{name}"
        demo = file["data"][name]
        states, actions = array_at(demo, "states", where), array_at(demo, "actions", where)
        if states.ndim != 2 or actions.ndim != 2 or len(states) != len(actions):
            raise HarnessError(f"{where}: states {states.shape} and actions {actions.shape} must be (T, n) and "
                               "(T, m), one state before each action")
        read_finite(states, f"{where}/states")
        read_finite(actions, f"{where}/actions", np.float32)


def import_robomimic(suite: Suite, path: Path, out: Path, *, overwrite: bool = False,
                     image_size: tuple[int, int] | None = None, camera: str | None = None,
                     max_demos: int | None = None, progress: bool = True) -> ImportResult:
    from harness.suites.robosuite import TASKS

    path = Path(path)
    if not path.is_file():
        raise HarnessError(f"{path}: no such file")
    env_name = read_env_name(path)
    task = next((name for name, spec in TASKS.items() if spec.env_name == env_name), None)
    if task is None:
        raise HarnessError(f"{path}: robomimic env {env_name!r} is not a task of suite {suite.name}; "
                           f"known: {', '.join(spec.env_name for spec in TASKS.values())}")
    with open_hdf5(path) as file:
        names = _demo_names(file["data"], path)[:max_demos]
        if not names:
            raise HarnessError(f"{path}: no demo_N groups under data")
        _check_demos(file, names, path)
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
        with open_hdf5(path) as file:
            for name in names:  # every demo's widths against the model, before the store is begun
                states, actions = file["data"][name]["states"], file["data"][name]["actions"]
                if states.shape[1] != state_size:
                    raise HarnessError(
                        f"{path}: {name} states have {states.shape[1:]} values per step; our {task} model has "
                        f"1 + nq + nv = {state_size} (the file was recorded with another robosuite model)")
                if actions.shape[1] != env.action_dim:
                    raise HarnessError(f"{path}: {name} actions are {actions.shape}, expected "
                                       f"({len(states)}, {env.action_dim})")
            with DemoWriter(out, attrs, overwrite=overwrite) as writer:
                for name in tqdm(names, desc=f"import {task}", unit="demo", disable=not progress):
                    demo = file["data"][name]
                    states = read_finite(demo["states"], f"{path}: data/{name}/states")
                    actions = read_finite(demo["actions"], f"{path}: data/{name}/actions", np.float32)
                    # A reset first, as robomimic's `reset_to` does: robosuite's per-episode set-up (its
                    # controller, its visualisation sites hidden) before the recorded states are set.
                    index = int(name[5:])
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
