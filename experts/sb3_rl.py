"""Reinforcement-learning experts: stable-baselines3 (or sb3-contrib) agents trained on a suite's state
observation with its dense reward, then used by `harness collect` like any other expert.

An expert lives in ``<root>/<suite>/<task>/``: ``expert.zip`` (the best evaluated agent),
``expert_normalize.npz`` (the observation statistics it acts through, when trained with ``normalize``),
``expert.json`` (algorithm, hyper-parameters, steps, seeds, simulator options, the measured success
curve, provenance, the sha256 of each of the expert's files; rewritten with each new best agent,
``finished`` once training ends), ``learning_curve.png``, and ``checkpoint.zip`` +
``checkpoint_normalize.npz`` + ``checkpoint.json`` (and SAC/TQC's replay buffer) to resume from, or to
train on past the first step target.

Experts are shipped and downloaded: statistics are plain arrays (numpy without pickle), and every file
an agent is loaded from (stable-baselines3's zip deserialises objects with cloudpickle, its replay
buffer is a pickle) is checked against the sha256 its JSON record holds before it is opened, so a
record one can read pins the binary beside it. A truncated or replaced file is one error, never a
traceback or code run on load. The root is
``$HARNESS_EXPERTS`` or the repository's ``experts/trained``. A folder is trained by one process at a
time (a lock); a finished expert is replaced only with ``--restart``.

Seeds: each training env draws its layouts from a block of its own (``seeding.rl_training_episode_seed``),
and a resumed training goes on where each env stopped; the success that selects the expert is measured
on a range of its own (``seeding.rl_selection_episode_seed``). Neither meets the demonstration or the
evaluation layouts, so `harness expert-success` measures the selected expert on layouts that took no
part in choosing it.

Measurements come at the start of a rollout, after the previous one's update, so the agent measured
(and kept, and checkpointed) is the one trained on every step so far.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness import provenance, seeding
from harness.atomic import json_writer, write_atomic_together
from harness.data.collect import MeasuredSuccess
from harness.errors import HarnessError
from harness.locks import Lock
from harness.schema import check_keys, from_mapping
from harness.suites.rollout import run_episode

RL_PACKAGES = ("stable-baselines3", "sb3-contrib", "gymnasium")
# What a checkpoint's layouts were drawn by: a checkpoint of another scheme is refused by name.
LAYOUT_SCHEME = "rl_training_episode_seed, resumed where each env stopped; selection on rl_selection_episode_seed"
ALGORITHMS = {"ppo": ("stable_baselines3", "PPO"), "sac": ("stable_baselines3", "SAC"), "tqc": ("sb3_contrib", "TQC")}
ON_POLICY = {"ppo"}
# Defaults per algorithm (stable-baselines3's, with the wider networks manipulation tasks need).
# `normalize` is not an algorithm argument: it wraps the training envs in VecNormalize (running mean and
# variance of observations, returns scaled), as RL Baselines3 Zoo does for PPO on MuJoCo tasks; the
# expert keeps the observation statistics it was evaluated with. Adroit's rewards reach +10 a step
# (the door's opening bonus) beside -0.1-scale shaping terms, a spread PPO's value loss suffers from.
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo": {"learning_rate": 3e-4, "n_steps": 1024, "batch_size": 256, "n_epochs": 10, "gamma": 0.99,
            "gae_lambda": 0.95, "ent_coef": 0.0, "net_arch": [256, 256], "normalize": True},
    "sac": {"learning_rate": 3e-4, "buffer_size": 1_000_000, "batch_size": 256, "gamma": 0.99, "tau": 0.005,
            "learning_starts": 1000, "train_freq": 1, "gradient_steps": 1, "net_arch": [256, 256], "normalize": False},
    "tqc": {"learning_rate": 3e-4, "buffer_size": 1_000_000, "batch_size": 256, "gamma": 0.99, "tau": 0.005,
            "learning_starts": 1000, "train_freq": 1, "gradient_steps": 1, "net_arch": [256, 256], "normalize": False},
}


def experts_root() -> Path:
    return Path(os.environ.get("HARNESS_EXPERTS", provenance.REPO_ROOT / "experts" / "trained"))


def _algorithm_class(algo: str):
    if algo not in ALGORITHMS:
        raise HarnessError(f"unknown algorithm {algo!r}; known: {', '.join(ALGORITHMS)}")
    module, name = ALGORITHMS[algo]
    try:
        return getattr(__import__(module, fromlist=[name]), name)
    except ImportError as exc:
        raise HarnessError(f"{module} is not installed ({exc}); install it with: pip install -e '.[rl]'") from exc


@dataclass(frozen=True)
class RLTrainingConfig:
    suite: str
    task: str
    algo: str
    steps: int
    seed: int = 0
    n_envs: int = 1
    eval_every: int = 10_000
    eval_episodes: int = 20
    hyperparameters: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not 0 <= self.seed <= seeding.MAX_RL_SEED:
            raise HarnessError(f"--seed must be in [0, {seeding.MAX_RL_SEED}] for an RL expert, got {self.seed}")
        if not 1 <= self.n_envs <= seeding.MAX_RL_ENVS:
            raise HarnessError(f"--envs must be in [1, {seeding.MAX_RL_ENVS}], got {self.n_envs}")
        if self.algo not in HYPERPARAMETERS:
            raise HarnessError(f"unknown algorithm {self.algo!r}; known: {', '.join(HYPERPARAMETERS)}")
        unknown = sorted(set(self.hyperparameters) - set(HYPERPARAMETERS[self.algo]))
        if unknown:
            raise HarnessError(f"{self.algo} has no hyper-parameter {', '.join(unknown)}; "
                               f"known: {', '.join(HYPERPARAMETERS[self.algo])}")
        coerced = {key: _coerce(key, value, HYPERPARAMETERS[self.algo][key])
                   for key, value in self.hyperparameters.items()}
        object.__setattr__(self, "hyperparameters", coerced)

    def resolved_hyperparameters(self) -> dict[str, Any]:
        return {**HYPERPARAMETERS[self.algo], **self.hyperparameters}

    def same_run(self, simulator_options: dict[str, Any]) -> dict[str, Any]:
        """What must match for a checkpoint to be resumed (the step target may grow): the config, every
        resolved hyper-parameter (a default that changed refuses an old checkpoint by name) and the
        suite's simulator options (e.g. Adroit's dense reward)."""
        values = dataclasses.asdict(self)
        values.pop("steps")
        return {**values, "hyperparameters": self.resolved_hyperparameters(), "simulator_options": simulator_options,
                "layouts": LAYOUT_SCHEME}

    def command_line(self) -> str:
        overrides = "".join(f" --hp {key}={json.dumps(value)}" for key, value in sorted(self.hyperparameters.items()))
        return (f"harness expert train --suite {self.suite} --task {self.task} --algo {self.algo} "
                f"--steps {self.steps} --seed {self.seed} --envs {self.n_envs} --eval-every {self.eval_every} "
                f"--eval-episodes {self.eval_episodes}{overrides}")


# The values stable-baselines3 accepts: it asserts, or fails mid-training, on others (PPO needs two
# samples in a minibatch to normalise advantages).
VALID_RANGES: dict[str, tuple[str, Any]] = {
    "learning_rate": ("above 0", lambda v: v > 0), "gamma": ("in (0, 1]", lambda v: 0 < v <= 1),
    "gae_lambda": ("in [0, 1]", lambda v: 0 <= v <= 1), "tau": ("in (0, 1]", lambda v: 0 < v <= 1),
    "ent_coef": ("at least 0", lambda v: v >= 0), "n_steps": ("at least 2", lambda v: v >= 2),
    "batch_size": ("at least 2", lambda v: v >= 2), "n_epochs": ("at least 1", lambda v: v >= 1),
    "buffer_size": ("at least 1", lambda v: v >= 1), "learning_starts": ("at least 0", lambda v: v >= 0),
    "train_freq": ("at least 1", lambda v: v >= 1), "gradient_steps": ("at least 1", lambda v: v >= 1),
}


def _coerce(key: str, value: Any, default: Any) -> Any:
    """An override as the type of its default, in its valid range, or one HarnessError: YAML reads `1e-4`
    as a string, and stable-baselines3 would fail deep inside on it."""
    coerced = _as_type_of(key, value, default)
    if key in VALID_RANGES and not VALID_RANGES[key][1](coerced):
        raise HarnessError(f"hyper-parameter {key}: must be {VALID_RANGES[key][0]}, got {value!r}")
    return coerced


def _as_type_of(key: str, value: Any, default: Any) -> Any:
    def number(kind):
        try:
            parsed = float(value) if isinstance(value, (int, float, str)) and not isinstance(value, bool) else None
        except ValueError:
            parsed = None
        if parsed is not None and not math.isfinite(parsed):  # inf passes every range check, then fails in torch
            raise HarnessError(f"hyper-parameter {key}: must be a finite number, got {value!r}")
        if parsed is None or (kind is int and not parsed.is_integer()):
            raise HarnessError(f"hyper-parameter {key}: expected {'an integer' if kind is int else 'a number'}, "
                               f"got {value!r}")
        return kind(parsed)

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise HarnessError(f"hyper-parameter {key}: expected true or false, got {value!r}")
        return value
    if isinstance(default, (int, float)):
        return number(type(default))
    if isinstance(default, list):
        widths = isinstance(value, list) and value and all(type(v) is int and v > 0 for v in value)  # not bool
        if not widths:
            raise HarnessError(f"hyper-parameter {key}: expected a list of layer widths such as [256, 256], "
                               f"got {value!r}")
        return value
    return value


@dataclass(frozen=True)
class SuccessPoint:
    """One measurement of a training: the agent after `steps` environment steps."""

    steps: int
    success: float  # over the selection layouts
    train_return: float | None = None  # the mean return of its last training episodes (absent in old records)


@dataclass(frozen=True)
class ExpertRecord:
    """expert.json: what an RL expert is, how it was trained and selected, and the sha256 of each file it
    is loaded from. Written with each new best agent (`finished` once training ends)."""

    suite: str
    task: str
    algorithm: str
    config: dict[str, Any]  # RLTrainingConfig's fields
    hyperparameters: dict[str, Any]  # resolved: the defaults with the overrides
    steps: int
    finished: bool
    training_seeds: str
    evaluation_seeds: str
    success_curve: tuple[SuccessPoint, ...]
    success: float  # the best point's: the expert's measured success, which collection plans its attempts by
    expert_steps: int  # the expert is the agent of the first measurement at the best success
    train_seconds: float
    simulator_versions: dict[str, Any]
    simulator_options: dict[str, Any]
    provenance: dict[str, Any]
    rl_packages: dict[str, Any]
    reproduce: str
    files: dict[str, str]  # file name -> sha256, checked before the file is opened

    @property
    def loaded_from(self) -> list[str]:
        """The files an expert is loaded from, beside its record."""
        return ["expert.zip"] + (["expert_normalize.npz"] if self.hyperparameters.get("normalize") else [])

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def read(cls, path: Path) -> ExpertRecord:
        """The record at `path`, or one HarnessError saying why it is not one."""
        try:
            values = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise HarnessError(f"the RL expert's record {path} is unreadable ({exc})") from exc
        where = f"the RL expert's record {path}"
        if isinstance(values, dict) and "files" not in values:
            raise HarnessError(f"{where} records no sha256 of its files (written before they were recorded): "
                               f"retrain it with `{values.get('reproduce', 'harness expert train')} --restart`")
        check_keys(cls, values, where)
        points = values["success_curve"]
        if not isinstance(points, list) or not points:
            raise HarnessError(f"{where}: success_curve should be a non-empty list")
        curve = tuple(from_mapping(SuccessPoint, point, f"{where}, success_curve") for point in points)
        if not 0.0 <= values["success"] <= 1.0:
            raise HarnessError(f"{where}: success should be in [0, 1], got {values['success']!r}")
        return cls(**{**values, "success_curve": curve})


def _state_env(suite, task: str, seed: int, env_index: int, first_episode: int):
    """One suite env as a gymnasium env on its state vector, each episode a fresh layout of its own block
    (`seeding.rl_training_episode_seed`), counting on from `first_episode` (the layouts a resumed
    training has already used are not drawn again)."""
    import gymnasium

    class SuiteStateEnv(gymnasium.Env):
        def __init__(self):
            self.env = suite.make_env(task, render=False)
            self.episodes_started = first_episode
            state = self.env.reset(seeding.rl_training_episode_seed(seed, env_index, first_episode))["state"]
            self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, state.shape, np.float32)
            self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.env.action_dim,), np.float32)
            self._t = 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self._t = 0
            layout = seeding.rl_training_episode_seed(seed_of_expert, env_index, self.episodes_started)
            self.episodes_started += 1
            return self.env.reset(layout)["state"].astype(np.float32), {}

        def step(self, action):
            obs, success, info = self.env.step(action)
            self._t += 1
            terminated = success and self.env.success_rule == "first"
            truncated = self._t >= self.env.max_episode_steps
            return obs["state"].astype(np.float32), info["reward"], terminated, truncated, {"is_success": success}

        def close(self):
            self.env.close()

    seed_of_expert = seed  # gymnasium's reset(seed=...) shadows the name inside the class
    return SuiteStateEnv()


def _vector_env(suite, task: str, config: RLTrainingConfig, first_episodes: list[int], normalizer: Path | None):
    """The training envs, env i drawing its layouts from episode `first_episodes[i]` of its block; with
    `normalize`, wrapped in VecNormalize (its statistics read from `normalizer`, an .npz, when resuming)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    # VecMonitor inside VecNormalize: the episode returns it reports are the task's own rewards.
    env = VecMonitor(DummyVecEnv([(lambda i=i: _state_env(suite, task, config.seed, i, first_episodes[i]))
                                  for i in range(config.n_envs)]))
    params = config.resolved_hyperparameters()
    if not params["normalize"]:
        return env
    normalized = VecNormalize(env, gamma=params["gamma"])
    if normalizer is not None:
        statistics = read_statistics(normalizer)
        for name in ("obs_rms", "ret_rms"):
            rms = getattr(normalized, name)
            rms.mean, rms.var, rms.count = (statistics[f"{name}_{key}"] for key in ("mean", "var", "count"))
    return normalized


# VecNormalize's state as plain arrays: what acting needs (obs_rms, epsilon, clip_obs) and what training
# goes on from (ret_rms); VecNormalize.save would pickle the object.
STATISTICS = ("obs_rms_mean", "obs_rms_var", "obs_rms_count", "ret_rms_mean", "ret_rms_var", "ret_rms_count",
              "epsilon", "clip_obs")


def statistics_bytes(env) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, obs_rms_mean=env.obs_rms.mean, obs_rms_var=env.obs_rms.var, obs_rms_count=env.obs_rms.count,
             ret_rms_mean=env.ret_rms.mean, ret_rms_var=env.ret_rms.var, ret_rms_count=env.ret_rms.count,
             epsilon=env.epsilon, clip_obs=env.clip_obs)
    return buffer.getvalue()


def read_statistics(path: Path) -> dict[str, np.ndarray]:
    """The statistics of an .npz (never unpickled), each finite, or one HarnessError."""
    try:
        with np.load(path, allow_pickle=False) as file:
            statistics = {key: np.asarray(file[key], dtype=np.float64) for key in STATISTICS}
    except (OSError, ValueError, KeyError) as exc:  # not an npz, a pickled array, a missing entry
        raise HarnessError(f"{path} is not the observation statistics of an expert ({exc})") from exc
    if not all(np.isfinite(value).all() for value in statistics.values()):
        raise HarnessError(f"{path}: its observation statistics are not finite")
    return statistics


def normalized_by(statistics: dict[str, np.ndarray]):
    """VecNormalize's normalize_obs with frozen statistics."""
    mean, scale = statistics["obs_rms_mean"], np.sqrt(statistics["obs_rms_var"] + statistics["epsilon"])
    clip = float(statistics["clip_obs"])
    return lambda state: np.clip((state.astype(np.float32) - mean) / scale, -clip, clip).astype(np.float32)


def file_hashes(files: dict[str, bytes]) -> dict[str, str]:
    return {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}


def check_hashes(folder: Path, hashes: Any, names: list[str], record: Path, fix: str) -> None:
    """Before any of `names` is opened: each one's sha256 is the one `record` holds for it."""
    if not isinstance(hashes, dict):
        raise HarnessError(f"{record} records no sha256 of its files (written before they were recorded, or "
                           f"edited); {fix}")
    for name in names:
        path = folder / name
        if not isinstance(hashes.get(name), str):
            raise HarnessError(f"{record} records no sha256 of {name}; {fix}")
        if not path.is_file() or provenance.file_sha256(path) != hashes[name]:
            raise HarnessError(f"{path} is not the file {record.name} records (truncated, replaced or missing: "
                               f"its sha256 differs); {fix}")


def _observation_transform(env):
    """What the agent sees of a raw state: VecNormalize's (frozen) observation statistics, or the state."""
    from stable_baselines3.common.vec_env import VecNormalize

    if isinstance(env, VecNormalize):
        return lambda state: env.normalize_obs(state.astype(np.float32)).astype(np.float32)
    return lambda state: state.astype(np.float32)


def training_return(model) -> float | None:
    """Mean return (the task's dense reward) of the agent's last 100 training episodes: progress that
    success at 0% does not show."""
    returns = [episode["r"] for episode in model.ep_info_buffer or []]
    return float(np.mean(returns)) if returns else None


def measure_success(model, env, episodes: int, seed: int, transform=lambda state: state.astype(np.float32)) -> float:
    """Deterministic success over the selection layouts of the expert's seed: layouts it never trained
    on, and none of those it will demonstrate on or policies are evaluated on."""

    def act(obs):
        return model.predict(transform(obs["state"]), deterministic=True)[0]

    wins = sum(run_episode(env, act, seeding.rl_selection_episode_seed(seed, i)).success for i in range(episodes))
    return wins / episodes


def _build_model(config: RLTrainingConfig, env):
    algo_class = _algorithm_class(config.algo)
    params = config.resolved_hyperparameters()
    net_arch = params.pop("net_arch")
    params.pop("normalize")
    return algo_class("MlpPolicy", env, seed=config.seed, verbose=0, policy_kwargs={"net_arch": net_arch},
                      device="cpu", **params)


@dataclass(frozen=True)
class ExpertFolder:
    """The files of one expert folder: the expert (agent, statistics, record, curve) and its training state."""

    path: Path

    agent = property(lambda self: self.path / "expert.zip")
    statistics = property(lambda self: self.path / "expert_normalize.npz")
    record = property(lambda self: self.path / "expert.json")
    curve = property(lambda self: self.path / "learning_curve.png")
    checkpoint = property(lambda self: self.path / "checkpoint.zip")
    checkpoint_statistics = property(lambda self: self.path / "checkpoint_normalize.npz")
    state = property(lambda self: self.path / "checkpoint.json")
    replay_buffer = property(lambda self: self.path / "replay_buffer.pkl")
    lock = property(lambda self: self.path / ".lock")

    def read_json(self, path: Path, what: str, fix: str = "pass --restart to train afresh") -> dict[str, Any]:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise HarnessError(f"{path} ({what}) is unreadable ({exc}); {fix}") from exc


def _check_folder(folder: ExpertFolder, config: RLTrainingConfig, identity: dict[str, Any],
                  restart: bool) -> dict[str, Any] | None:
    """Before any env is built: the training state to resume (None: train afresh), or one HarnessError
    saying why this folder cannot take this training."""
    for path in (folder.path, *folder.path.parents):
        if path.exists() and not path.is_dir():
            raise HarnessError(f"--out: {path} is a file, not a folder")
    if restart:
        return None
    if not folder.state.exists():
        if folder.record.exists():
            kept = folder.read_json(folder.record, "the expert's record")
            raise HarnessError(f"{folder.path} holds a finished expert ({kept.get('algorithm')}, {kept.get('steps')} "
                               "steps) and no checkpoint to go on from; pass --restart to replace it, or --out "
                               "for another experts root")
        return None
    previous = folder.read_json(folder.state, "the training checkpoint")
    if previous.get("config") != identity:
        changed = sorted(k for k in identity if (previous.get("config") or {}).get(k) != identity[k])
        raise HarnessError(f"{folder.path} holds an expert in training under another config ({', '.join(changed)}); "
                           "pass --restart to train it afresh")
    needed = [folder.checkpoint] + ([folder.checkpoint_statistics]
                                    if config.resolved_hyperparameters()["normalize"] else [])
    if config.algo not in ON_POLICY:
        needed.append(folder.replay_buffer)
    missing = [path.name for path in needed if not path.exists()]
    if missing:
        raise HarnessError(f"{folder.path}: the checkpoint lacks {', '.join(missing)}; pass --restart to train "
                           "it afresh")
    check_hashes(folder.path, previous.get("files"), [path.name for path in needed], folder.state,
                 "pass --restart to train it afresh")
    done = previous["state"]["steps_done"]
    # Training stops at the first rollout past its target, so `done` may exceed it: the target recorded
    # (the reproduce command's --steps) goes on, and finds nothing left to train.
    target = previous["state"].get("steps_target", done)
    if config.steps < target:
        raise HarnessError(f"{folder.path} has trained {done} steps already (to a target of {target}): --steps "
                           f"must be at least {target} (the step target may only grow)")
    return previous["state"]


def train_expert(suite, config: RLTrainingConfig, out_root: Path | None = None, *, restart: bool = False,
                 progress: bool = True) -> ExpertRecord:
    """Train (or resume) an RL expert; returns its expert.json record."""
    suite.check_task(config.task)
    _algorithm_class(config.algo)  # installed, or one error before anything is built
    folder = ExpertFolder(Path(out_root or experts_root()) / suite.name / config.task)
    identity = config.same_run(suite.config.simulator_options)
    _check_folder(folder, config, identity, restart)
    folder.path.mkdir(parents=True, exist_ok=True)
    lock = Lock(folder.lock)
    if not lock.acquire(wait=False):
        raise HarnessError(f"{folder.path} is in use by {lock.holder()}")
    try:
        return _train_locked(suite, config, folder, identity, restart, progress)
    finally:
        lock.release()


def _train_locked(suite, config: RLTrainingConfig, folder: ExpertFolder, identity: dict[str, Any], restart: bool,
                  progress: bool) -> ExpertRecord:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    algo_class = _algorithm_class(config.algo)
    state = _check_folder(folder, config, identity, restart)  # again, now that no other process can change it
    if state is None:
        # Training afresh: nothing of an earlier training (another algorithm's replay buffer, its
        # statistics, its expert) may be mixed with this one's files.
        for stale in (folder.checkpoint, folder.checkpoint_statistics, folder.state, folder.replay_buffer,
                      folder.agent, folder.statistics, folder.record, folder.curve):
            stale.unlink(missing_ok=True)
        state = {"steps_done": 0, "curve": [], "seconds": 0.0, "best_success": -1.0,
                 "episodes_started": [0] * config.n_envs}
    state["steps_target"] = config.steps
    resuming = state["steps_done"] > 0
    # One torch thread per learner: with two, PPO ran 7x slower on this 2-core machine (simulators.md).
    torch.set_num_threads(1)
    env = _vector_env(suite, config.task, config, state["episodes_started"],
                      folder.checkpoint_statistics if resuming and config.resolved_hyperparameters()["normalize"]
                      else None)
    transform = _observation_transform(env)
    if resuming:  # its files' hashes were checked against checkpoint.json by _check_folder
        try:
            model = algo_class.load(folder.checkpoint, env=env, device="cpu")
            if config.algo not in ON_POLICY:
                model.load_replay_buffer(folder.replay_buffer)
        except Exception as exc:  # a file its own sha256 matches yet stable-baselines3 refuses
            env.close()
            raise HarnessError(f"{folder.checkpoint} cannot be loaded ({exc.__class__.__name__}: {exc}); pass "
                               "--restart to train it afresh") from exc
        if progress:
            print(f"resumed {folder.path} at step {state['steps_done']}")
    else:
        model = _build_model(config, env)
    eval_env = suite.make_env(config.task, render=False)
    segment_started = [time.perf_counter()]

    def record_of(finished: bool) -> ExpertRecord:
        best = next(point for point in state["curve"] if point["success"] == state["best_success"])
        return ExpertRecord(
            suite=suite.name, task=config.task, algorithm=config.algo, config=dataclasses.asdict(config),
            hyperparameters=config.resolved_hyperparameters(), steps=state["steps_done"], finished=finished,
            training_seeds="seeding.rl_training_episode_seed(seed, env, i): env i's own block of layouts",
            evaluation_seeds=f"seeding.rl_selection_episode_seed(seed, i), i < {config.eval_episodes}",
            success_curve=tuple(SuccessPoint(**point) for point in state["curve"]), success=state["best_success"],
            expert_steps=best["steps"], train_seconds=state["seconds"] + time.perf_counter() - segment_started[0],
            simulator_versions=suite.versions(), simulator_options=suite.config.simulator_options,
            provenance=provenance.environment(), rl_packages=provenance.package_versions(RL_PACKAGES),
            reproduce=config.command_line(), files=state["expert_files"])

    def agent_files(agent, agent_path: Path, statistics_path: Path, hashes: dict[str, str]) -> dict[Path, Any]:
        """Writers of an agent and its statistics, each adding its file's sha256 to `hashes`."""
        files = {agent_path: lambda tmp: agent.save(tmp)}
        if hasattr(env, "obs_rms"):
            files[statistics_path] = lambda tmp: tmp.write_bytes(statistics_bytes(env))
        return {path: _hashing(write, path.name, hashes) for path, write in files.items()}

    def measure_and_keep(agent) -> None:
        """Success of the agent as trained so far; a new best becomes the expert (agent, statistics and
        record together); then a checkpoint to resume from."""
        state["steps_done"] = int(agent.num_timesteps)
        state["episodes_started"] = [int(n) for n in env.get_attr("episodes_started")]
        success = measure_success(agent, eval_env, config.eval_episodes, config.seed, transform)
        state["curve"].append({"steps": state["steps_done"], "success": success,
                               "train_return": training_return(agent)})
        bar.set_postfix(success=f"{100 * success:.0f}%")
        if success > state["best_success"]:
            state["best_success"] = success
            # The record is written last, once the files before it have their hashes.
            state["expert_files"] = {}
            write_atomic_together({**agent_files(agent, folder.agent, folder.statistics, state["expert_files"]),
                                   folder.record: lambda tmp: json_writer(record_of(finished=False).to_json())(tmp)})
        checkpoint_files: dict[str, str] = {}
        files = agent_files(model, folder.checkpoint, folder.checkpoint_statistics, checkpoint_files)
        if config.algo not in ON_POLICY:
            files[folder.replay_buffer] = _hashing(lambda tmp: model.save_replay_buffer(tmp), folder.replay_buffer.name,
                                                   checkpoint_files)
        state["seconds"] += time.perf_counter() - segment_started[0]
        segment_started[0] = time.perf_counter()
        checkpoint = {"config": identity, "state": state, "files": checkpoint_files}
        files[folder.state] = lambda tmp: json_writer(checkpoint)(tmp)
        write_atomic_together(files)

    bar = tqdm(total=config.steps, initial=state["steps_done"], desc=f"{config.algo} {config.task}",
               unit="step", disable=not progress)

    class Progress(BaseCallback):
        def _on_step(self) -> bool:
            bar.update(self.training_env.num_envs)
            return True

        def _on_rollout_start(self) -> None:
            # A rollout starts after the previous one's update (PPO) or gradient steps (SAC/TQC): the
            # agent measured and checkpointed here is the one trained on every step so far, and a PPO
            # checkpoint holds no half-collected rollout that a resume would lose.
            last = state["curve"][-1]["steps"] if state["curve"] else 0
            if self.model.num_timesteps >= (last // config.eval_every + 1) * config.eval_every:
                measure_and_keep(self.model)

    remaining = config.steps - state["steps_done"]
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=Progress(), reset_num_timesteps=False, progress_bar=False)
        if not state["curve"] or state["curve"][-1]["steps"] != model.num_timesteps:
            measure_and_keep(model)  # the agent after its last update
    finally:
        bar.close()
        env.close()
        eval_env.close()
    record = record_of(finished=True)
    write_atomic_together({folder.record: json_writer(record.to_json()),
                           folder.curve: lambda tmp: _plot_curve(record, tmp)})
    return record


def _hashing(write, name: str, hashes: dict[str, str]):
    """`write` (an atomic writer of file `name`), then the sha256 of what it wrote into `hashes`."""
    def hashed(tmp: Path) -> None:
        write(tmp)
        hashes[name] = provenance.file_sha256(tmp)
    return hashed


def _plot_curve(record: ExpertRecord, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [point.steps for point in record.success_curve]
    success = [100 * point.success for point in record.success_curve]
    figure, axis = plt.subplots(figsize=(5.6, 3.2))
    axis.plot(steps, success, marker="o", label="success (layouts it never trained on)")
    axis.set(xlabel="environment steps", ylabel="success (%)", ylim=(-2, 102),
             title=f"{record.algorithm.upper()} expert, {record.suite} {record.task}")
    axis.grid(alpha=0.3)
    returns = [(point.steps, point.train_return) for point in record.success_curve if point.train_return is not None]
    if returns:  # curves recorded before returns were logged have none
        twin = axis.twinx()
        twin.plot([steps for steps, _ in returns], [value for _, value in returns], color="tab:orange",
                  linestyle="--", label="training return")
        twin.set_ylabel("mean training return", color="tab:orange")
        lines = axis.get_lines() + twin.get_lines()
        # Above the axes: inside, it hid the points of a curve that stays low (Pen's SAC).
        axis.legend(lines, [line.get_label() for line in lines], loc="lower center", bbox_to_anchor=(0.5, 1.1),
                    ncol=2, fontsize=8, frameon=False)
    figure.tight_layout()
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)


class RLExpert:
    """A trained RL expert of one suite: acts on the state vector, deterministically."""

    kind = "rl"
    suite_name: str = ""

    @classmethod
    def unavailable(cls, task: str) -> str | None:
        return cls._record_of(task)[1]

    @classmethod
    def _record_of(cls, task: str) -> tuple[ExpertRecord | None, str | None]:
        """The expert's record with every file it is loaded from beside it, or why there is none."""
        directory = experts_root() / cls.suite_name / task
        if not (directory / "expert.json").exists():
            return None, (f"no trained RL expert for {cls.suite_name}/{task} in {directory.parent.parent}; train "
                          f"one with `harness expert train --suite {cls.suite_name} --task {task} --algo ppo "
                          "--steps N` (or set HARNESS_EXPERTS)")
        try:
            record = ExpertRecord.read(directory / "expert.json")
        except HarnessError as exc:
            return None, str(exc)
        missing = [name for name in record.loaded_from if not (directory / name).exists()]
        if missing:
            pickled = (" (its expert_normalize.pkl, a pickle of an older harness, can run code when loaded "
                       "and is not read: retrain it with --restart)"
                       if (directory / "expert_normalize.pkl").exists() else "")
            return None, (f"the RL expert in {directory} lacks {', '.join(missing)} "
                          f"(an expert is every file beside expert.json){pickled}")
        return record, None

    def __init__(self, task: str):
        record, reason = self._record_of(task)
        if reason:
            raise HarnessError(reason)
        self.directory = directory = experts_root() / self.suite_name / task
        self.record = record
        check_hashes(directory, self.record.files, self.record.loaded_from, directory / "expert.json",
                     f"retrain it: {self.record.reproduce} --restart")
        self._transform = _observation_transform(None)
        if "expert_normalize.npz" in self.record.loaded_from:
            self._transform = normalized_by(read_statistics(directory / "expert_normalize.npz"))
        try:
            self._model = _algorithm_class(self.record.algorithm).load(directory / "expert.zip", device="cpu")
        except Exception as exc:  # a file its recorded sha256 matches yet stable-baselines3 refuses
            raise HarnessError(f"{directory / 'expert.zip'} cannot be loaded ({exc.__class__.__name__})") from exc

    @property
    def summary(self) -> str:
        """For the expert table: the algorithm, the agent's steps and the size of what is shipped."""
        size = sum((self.directory / name).stat().st_size for name in self.record.loaded_from)
        return f"{self.record.algorithm.upper()}, {self.record.expert_steps / 1e6:.2f} M steps, {size / 1e6:.1f} MB"

    @property
    def measured_success(self) -> MeasuredSuccess:
        """The success it was selected with, as successes of episodes (collection plans its attempts by
        its lower confidence bound)."""
        episodes = int(self.record.config["eval_episodes"])
        return MeasuredSuccess(round(self.record.success * episodes), episodes)

    def reset(self, seed: int | None = None) -> None:  # seed: unused, the expert reacts to observations
        """The agent's policy is a function of the current state."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self._model.predict(self._transform(obs["state"]), deterministic=True)[0].astype(np.float32)

    @classmethod
    def train(cls, suite, task: str, algo: str, steps: int, *, seed: int, n_envs: int, eval_every: int,
              eval_episodes: int, hyperparameters: dict[str, Any], out: Path | None, restart: bool,
              progress: bool) -> ExpertRecord:
        """`harness expert train`, which reaches this expert through the registry (`<suite>-rl`): trains
        it on the task and returns its expert.json record."""
        config = RLTrainingConfig(suite.name, task, algo, steps, seed=seed, n_envs=n_envs, eval_every=eval_every,
                                  eval_episodes=eval_episodes, hyperparameters=hyperparameters)
        return train_expert(suite, config, out, restart=restart, progress=progress)


def _suite_expert(name: str) -> type[RLExpert]:
    doc = f"A stable-baselines3 agent trained on the state of a task of the {name} suite (harness expert train)."
    return type(f"{name.capitalize()}RLExpert", (RLExpert,), {"suite_name": name, "suites": (name,), "__doc__": doc})


AdroitRLExpert = _suite_expert("adroit")
MetaWorldRLExpert = _suite_expert("metaworld")
RobosuiteRLExpert = _suite_expert("robosuite")
