"""`harness import-maniskill`: ManiSkill trajectory files (its official demonstrations, or any file
its `RecordEpisode` wrapper wrote) replayed to RGB-D into our demo store.

ManiSkill's layout: ``NAME.h5`` holds ``traj_N`` groups, each with ``actions`` (T, A) and
``env_states`` (``actors/<name>`` and ``articulations/<name>``, T + 1 states: before each action and
after the last); ``NAME.json`` beside it names the environment, its control mode and, per episode,
the seed it was reset with. Each episode is reset with its seed (which builds its scene: sizes a
task draws there come from that seed, as in our suite), then every frame is rendered from its
recorded state, not by re-simulating the actions, so a replay cannot drift from the recording.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from harness import provenance
from harness.budgets import native_image_size
from harness.data.collect import outcome_attrs, store_attrs
from harness.data.demo_store import DemoWriter, check_output_dir
from harness.data.hdf5_input import NUMBERS, array_at, group_at, open_hdf5, read_finite
from harness.data.robomimic_import import ImportResult
from harness.errors import HarnessError
from harness.suites.base import Suite
from harness.suites.maniskill import task_specs


def read_metadata(path: Path) -> dict:
    meta_path = path.with_suffix(".json")
    if not meta_path.is_file():
        raise HarnessError(f"{path}: no {meta_path.name} beside it (ManiSkill writes the episodes' metadata there)")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as exc:  # ValueError: not UTF-8, or not JSON
        raise HarnessError(f"{meta_path}: not readable JSON ({exc})") from exc
    if not (isinstance(meta, dict) and isinstance(meta.get("env_info"), dict)
            and isinstance(meta["env_info"].get("env_id"), str) and isinstance(meta.get("episodes"), list)):
        raise HarnessError(f"{meta_path}: not a ManiSkill trajectory metadata file (no env_info.env_id or episodes)")
    if not isinstance(meta["env_info"].get("env_kwargs", {}), dict):
        raise HarnessError(f"{meta_path}: env_info.env_kwargs is not a mapping")
    return meta


def _episode_ids_and_seeds(episodes: list, meta_path: Path) -> list[tuple[int, int]]:
    """Each listed episode's (episode_id, reset seed), or one HarnessError naming the entry."""
    def integer(value) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**32

    found = []
    for i, episode in enumerate(episodes):
        reset = episode.get("reset_kwargs", {}) if isinstance(episode, dict) else None
        if not isinstance(reset, dict):
            raise HarnessError(f"{meta_path}: episodes[{i}] is not a mapping with reset_kwargs a mapping")
        seed = episode.get("episode_seed", reset.get("seed"))
        if not integer(episode.get("episode_id")) or not integer(seed):
            raise HarnessError(f"{meta_path}: episodes[{i}] needs an integer episode_id and episode_seed (or "
                               f"reset_kwargs.seed) in [0, 2**32), got {episode.get('episode_id')!r} and {seed!r}")
        found.append((episode["episode_id"], seed))
    return found


def _check_trajectories(file, episodes: list[tuple[int, int]], path: Path) -> None:
    """Every trajectory to import, before any simulator work: a (T, A) array of finite actions and, under
    env_states, arrays of finite numbers with a state before each action (each read once, a bounded size)."""
    for episode_id, _ in episodes:
        name = f"traj_{episode_id}"
        where = f"{path}: {name}"
        if name not in file:
            raise HarnessError(f"{path}: its metadata lists {name}, which the file does not hold")
        trajectory = group_at(file, name, str(path))
        actions = array_at(trajectory, "actions", where)
        if actions.ndim != 2:
            raise HarnessError(f"{where}/actions is {actions.shape}, expected (T, action dimensions)")
        read_finite(actions, f"{where}/actions", np.float32)
        states = group_at(trajectory, "env_states", where)
        if not len(states):
            raise HarnessError(f"{where}/env_states holds no states")
        for kind in states:
            for state_name in group_at(states, kind, f"{where}/env_states"):
                state = array_at(group_at(states, kind, f"{where}/env_states"), state_name,
                                 f"{where}/env_states/{kind}", kinds="b" + NUMBERS, min_steps=len(actions))
                read_finite(state, f"{where}/env_states/{kind}/{state_name}")


def task_for(suite: Suite, env_id: str, task: str | None, path: Path) -> str:
    """The suite task the file demonstrates: `task` if given (PegInsertionSide is two tasks), else the
    only task of the suite on that environment."""
    candidates = [name for name, spec in task_specs(suite.config).items() if spec.env_id == env_id]
    if task is not None:
        if task not in candidates:
            raise HarnessError(f"{path}: records {env_id}, which is not task {task!r}; its tasks: "
                               f"{', '.join(candidates) or 'none of suite ' + suite.name}")
        return task
    if len(candidates) != 1:
        raise HarnessError(f"{path}: {env_id} is " + (f"tasks {', '.join(candidates)}: choose one with --task"
                                                       if candidates else f"not a task of suite {suite.name}"))
    return candidates[0]


def _state_at(group, index: int) -> dict:
    """ManiSkill's nested state dict (batch of one) of step `index` of an ``env_states`` group."""
    import torch

    return {kind: {name: torch.from_numpy(np.asarray(group[kind][name][index]))[None] for name in group[kind]}
            for kind in group}


def import_maniskill(suite: Suite, path: Path, out: Path, *, task: str | None = None, overwrite: bool = False,
                     image_size: tuple[int, int] | None = None, camera: str | None = None,
                     max_demos: int | None = None, progress: bool = True) -> ImportResult:
    path = Path(path)
    if not path.is_file():
        raise HarnessError(f"{path}: no such file")
    meta = read_metadata(path)
    env_id = meta["env_info"]["env_id"]
    task = task_for(suite, env_id, task, path)
    control = meta["env_info"].get("env_kwargs", {}).get("control_mode")
    ours = suite.options.control_mode
    if control != ours:
        raise HarnessError(f"{path}: recorded with control mode {control!r}; suite {suite.name} acts in {ours!r} "
                           "(convert it with ManiSkill's replay_trajectory -c, or set simulator_options.control_mode)")
    episodes = _episode_ids_and_seeds(meta["episodes"][:max_demos], path.with_suffix(".json"))
    if not episodes:
        raise HarnessError(f"{path}: its metadata lists no episodes")
    with open_hdf5(path) as file:
        _check_trajectories(file, episodes, path)
    check_output_dir(out, overwrite)  # fail before any simulator work
    started = time.perf_counter()
    image_size = tuple(image_size or native_image_size(suite.name))
    env = suite.make_env(task, image_size=image_size, camera=camera)
    attrs = store_attrs(suite, task, env, image_size, expert="maniskill-import", expert_kind="imported",
                        source_file=str(path.resolve()), source_sha256=provenance.file_sha256(path),
                        source_type=meta.get("source_type"),
                        episode_seed_scheme="each episode's reset seed in the file's metadata")
    successes = 0
    try:
        with open_hdf5(path) as file:
            for episode_id, _ in episodes:  # every trajectory's action width, before the store is begun
                actions = file[f"traj_{episode_id}"]["actions"]
                if actions.shape[1] != env.action_dim:
                    raise HarnessError(f"{path}: traj_{episode_id} actions are {actions.shape}, expected "
                                       f"(T, {env.action_dim})")
            with DemoWriter(out, attrs, overwrite=overwrite) as writer:
                for episode_id, seed in tqdm(episodes, desc=f"import {task}", unit="demo", disable=not progress):
                    name = f"traj_{episode_id}"
                    actions = read_finite(file[name]["actions"], f"{path}: {name}/actions", np.float32)
                    states = file[name]["env_states"]
                    env.reset(seed)
                    frames: dict[str, list[np.ndarray]] = {key: [] for key in env.observation_keys}
                    for index in range(len(actions)):
                        obs = env.observe_state(_state_at(states, index))
                        for key in frames:
                            frames[key].append(obs[key])
                    # The outcome of the last action: step it from the last recorded state before it.
                    _, success, _ = env.step(actions[-1])
                    successes += int(success)
                    writer.add_episode({**{key: np.stack(values) for key, values in frames.items()}, "action": actions},
                                       seed)
                content_hash = writer.commit(outcome_attrs(env, successes, len(episodes)))
                frames_total = writer.n_frames
    finally:
        env.close()
    return ImportResult(out, task, len(episodes), successes, frames_total, content_hash, time.perf_counter() - started)
