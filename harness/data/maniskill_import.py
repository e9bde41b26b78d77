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
    except ValueError as exc:
        raise HarnessError(f"{meta_path}: not JSON ({exc})") from exc
    if not (isinstance(meta, dict) and isinstance(meta.get("env_info"), dict) and "env_id" in meta["env_info"]
            and isinstance(meta.get("episodes"), list)):
        raise HarnessError(f"{meta_path}: not a ManiSkill trajectory metadata file (no env_info.env_id or episodes)")
    return meta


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
    import h5py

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
    episodes = meta["episodes"][:max_demos]
    if not episodes:
        raise HarnessError(f"{path}: its metadata lists no episodes")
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
        with h5py.File(path, "r") as file, DemoWriter(out, attrs, overwrite=overwrite) as writer:
            for episode in tqdm(episodes, desc=f"import {task}", unit="demo", disable=not progress):
                name = f"traj_{episode['episode_id']}"
                if name not in file:
                    raise HarnessError(f"{path}: its metadata lists {name}, which the file does not hold")
                actions = np.asarray(file[name]["actions"], dtype=np.float32)
                states = file[name]["env_states"]
                if actions.ndim != 2 or actions.shape[1] != env.action_dim:
                    raise HarnessError(f"{path}: {name} actions are {actions.shape}, expected (T, {env.action_dim})")
                seed = int(episode.get("episode_seed", episode.get("reset_kwargs", {}).get("seed")))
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
