"""Closed-loop evaluation of a policy: N episodes on evaluation seeds (disjoint from demo seeds),
observation history T_o, T_a actions executed from each predicted chunk of T_p.

Episodes run in worker processes (spawned, so each builds its own simulator and GL context after
the fork); a worker keeps its env and policy between evaluations and loads new weights each time.
"""

from __future__ import annotations

import contextlib
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from harness import seeding
from harness.atomic import write_atomic
from harness.budgets import RunConfig
from harness.devices import egl_device_for_worker
from harness.errors import HarnessError
from harness.evaluate.executors import SYNC, ChunkActor, Execution, predict_chunks
from harness.runs import EpisodeResult, EvalResult, Layout, RunDir
from harness.suites.base import Suite
from harness.suites.rollout import EpisodeInProgress, run_episode

# Worker-process state: env and policy are built once per process and reused.
_worker: dict[str, Any] = {}


def _worker_setup(threads: int, egl_devices: list[str | None]) -> None:
    """Runs first in each spawned worker: its CPU threads, and the GPU it renders on (before MuJoCo
    is imported, which reads MUJOCO_EGL_DEVICE_ID once)."""
    import multiprocessing

    import torch

    torch.set_num_threads(threads)
    identity = multiprocessing.current_process()._identity
    egl = egl_devices[(identity[0] - 1) % len(egl_devices)] if identity and egl_devices else None
    if egl is not None:
        os.environ["MUJOCO_EGL_DEVICE_ID"] = egl


def _make_env(config: RunConfig, suite: Suite, task: str):
    # What it computes is set before every episode (`observe_only`): the policy's keys, rgb for a video.
    return suite.make_env(task, image_size=tuple(config.image_size), camera=config.camera)


def _load_policy(config: RunConfig, context, weights_path: str, device: str):
    import torch

    from harness.policy_factory import build_policy

    policy = build_policy(config, context)
    policy.load_state_dict(torch.load(weights_path, map_location="cpu", weights_only=True))
    return policy.to(device).eval()


def _grow(envs: list, count: int, config: RunConfig, suite: Suite, task: str) -> list:
    """`envs` with at least `count` environments (a lockstep group's), built on first need."""
    while len(envs) < count:
        envs.append(_make_env(config, suite, task))
    return envs


@contextlib.contextmanager
def episode_rng(seed: int, device: str):
    """Within an episode, the policy's sampling noise comes from a generator seeded with the
    episode's seed, and the caller's generator state is given back afterwards. An episode's outcome
    is then a function of the weights and its seed alone, not of which pool worker ran it or what
    that worker ran before. Without this, identical weights on identical seeds gave 25% and 40% in two
    runs. In the in-process path, training's random stream is left as it was."""
    import torch

    devices = [torch.device(device).index or 0] if str(device).startswith("cuda") else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        yield


def write_video(path: Path, frames) -> None:
    """An mp4 of `frames`, atomically (ffmpeg writes a temp file beside it): a full or read-only folder is
    one HarnessError, and never leaves a partial video under the final name."""
    import imageio
    import imageio_ffmpeg

    def write(tmp: Path) -> None:
        # ffmpeg's own messages are silenced and its exit status is not checked by imageio: a video cut
        # short by a full disk is found by counting its frames back.
        imageio.mimwrite(tmp, frames, fps=20, macro_block_size=1, ffmpeg_log_level="quiet")
        try:
            written, _ = imageio_ffmpeg.count_frames_and_secs(str(tmp))
        except RuntimeError:
            raise OSError("ffmpeg cannot read it back: it was cut short (a full disk?)") from None
        if written != len(frames):
            raise OSError(f"ffmpeg wrote {written} of its {len(frames)} frames")

    try:
        write_atomic(path, write)
    except (OSError, RuntimeError) as exc:  # a broken pipe to ffmpeg, a file ffmpeg cannot read back
        reason = (str(exc).strip().splitlines() or [exc.__class__.__name__])[0]
        raise HarnessError(f"video {path} cannot be written ({reason})") from exc


def _episode_result(episode, seconds: float, video_dir: str | None) -> EpisodeResult:
    if "rgb" in episode.frames:
        write_video(Path(video_dir) / f"seed_{episode.seed}_{'success' if episode.success else 'fail'}.mp4",
                    episode.frames["rgb"])
    return EpisodeResult(episode.seed, bool(episode.success), episode.length, episode.length / seconds)


def _run_episodes(envs: list, policy, config: RunConfig, seeds: list[int], video_dir: str | None, videos: int,
                  execution: Execution, device: str) -> list[EpisodeResult]:
    """The episodes of `seeds`, one after another in envs[0], or, for synchronous execution with
    several envs, in lockstep groups of len(envs) (`_run_lockstep`)."""
    if len(envs) > 1 and not execution.asynchronous:
        return _run_lockstep(envs, policy, config, seeds, video_dir, videos, device)

    actor = ChunkActor(policy, config.horizons, execution, device)
    results = []
    for index, seed in enumerate(seeds):
        actor.reset()
        record = ("rgb",) if video_dir and index < videos else ()
        envs[0].observe_only((*policy.obs_keys, *record))  # a blind policy's env renders only for its videos
        started = time.perf_counter()
        with episode_rng(seed, device):  # around close() too: an asynchronous actor's thread draws until then
            try:
                episode = run_episode(envs[0], actor, seed, record=record, max_steps=config.eval.max_episode_steps)
            finally:
                actor.close()
        results.append(_episode_result(episode, time.perf_counter() - started, video_dir))
    return results


def _run_lockstep(envs: list, policy, config: RunConfig, seeds: list[int], video_dir: str | None, videos: int,
                  device: str) -> list[EpisodeResult]:
    """Synchronous execution of up to len(envs) episodes side by side: at each step, one batched
    inference predicts the chunks of every episode that needs one (with T_a fixed, all of them that
    are still running), as Diffusion Policy's vectorised env runners do. Each episode's sampling
    noise comes from its own generator seeded with its seed (`diffusion.noise_per_row`), the draws
    an episode run alone makes from torch's generator seeded alike (`episode_rng`): an episode gets
    the same noise beside any batch-mates. Batching still changes floating-point rounding (~1e-6 in
    an action), which a closed loop may amplify; bench/eval_lockstep.py counts the episodes that end
    otherwise. A policy that samples outside `diffusion.sample` (CARP) draws from the group's stream,
    seeded with its first episode seed."""
    import torch

    from policies.common.diffusion import noise_per_row

    results = []
    for first in range(0, len(seeds), len(envs)):
        group = seeds[first:first + len(envs)]
        actors = [ChunkActor(policy, config.horizons, SYNC, device) for _ in group]
        for actor in actors:
            actor.reset()
        records = [("rgb",) if video_dir and first + i < videos else () for i in range(len(group))]
        for env, record in zip(envs, records, strict=False):  # a blind policy's envs render only for its videos
            env.observe_only((*policy.obs_keys, *record))
        running = [EpisodeInProgress(env, seed, max_steps=config.eval.max_episode_steps, record=record)
                   for env, seed, record in zip(envs, group, records, strict=False)]  # a last group may be smaller
        noise = [torch.Generator(device).manual_seed(seed) for seed in group]
        started = time.perf_counter()
        seconds = [0.0] * len(group)
        with episode_rng(group[0], device):  # the caller's stream (training's) is given back afterwards
            while live := [i for i, episode in enumerate(running) if not episode.done]:
                due = [i for i in live if actors[i].observe(running[i].obs)]
                if due:
                    with noise_per_row([noise[i] for i in due]):
                        chunks = predict_chunks(policy, [actors[i].window() for i in due], device,
                                                config.horizons.obs_horizon)
                    for i, chunk in zip(due, chunks, strict=True):
                        actors[i].add_chunk(chunk)
                for i in live:
                    running[i].step(actors[i].next_action())
                    if running[i].done:
                        seconds[i] = time.perf_counter() - started
        results += [_episode_result(episode.episode, s, video_dir) for episode, s in zip(running, seconds, strict=True)]
    return results


@dataclass(frozen=True)
class WorkerReport:
    """A worker's episodes, and its CPU seconds since it started: the evaluator counts what is new
    since that worker's (its pid's) last report."""

    episodes: list[EpisodeResult]
    pid: int
    cpu_seconds: float
    ended: float  # time.time() at its end: wall clocks compare across processes


def _worker_evaluate(config: RunConfig, suite: Suite, task: str, context, weights_path: str, seeds: list[int],
                     video_dir: str | None, videos: int, execution: Execution, device: str) -> WorkerReport:
    import torch

    key = (task, config.hash())
    if _worker.get("key") != key:
        for env in _worker.get("envs", []):
            env.close()
        _worker["envs"], _worker["policy"] = [], _load_policy(config, context, weights_path, device)
        _worker["key"] = key
    else:
        _worker["policy"].load_state_dict(torch.load(weights_path, map_location="cpu", weights_only=True))
    envs = _grow(_worker["envs"], min(config.eval.batch, len(seeds)), config, suite, task)
    episodes = _run_episodes(envs, _worker["policy"], config, seeds, video_dir, videos, execution, device)
    return WorkerReport(episodes, os.getpid(), time.process_time(), time.time())


def _eval_result(results: list[EpisodeResult], seconds: float, cpu_seconds: float) -> EvalResult:
    return EvalResult(float(np.mean([r.success for r in results])), tuple(results), seconds, cpu_seconds)


class PendingEvaluation:
    """An evaluation running in the evaluator's worker processes: `result()` waits for it. Its wall
    seconds run from submission (`started`, time.time()) to its last worker's end; its CPU seconds are
    the caller's at submission plus what each worker (by pid) spent since its previous report."""

    def __init__(self, futures: list, seeds: list[int], started: float, caller_cpu_seconds: float,
                 worker_cpu_seconds: dict[int, float]):
        self._futures, self._seeds, self._started = futures, seeds, started
        self._caller_cpu, self._worker_cpu = caller_cpu_seconds, worker_cpu_seconds
        self._result: EvalResult | None = None

    @classmethod
    def finished(cls, result: EvalResult) -> PendingEvaluation:
        pending = cls([], [], 0.0, 0.0, {})
        pending._result = result
        return pending

    def done(self) -> bool:
        return self._result is not None or all(future.done() for future in self._futures)

    def result(self) -> EvalResult:
        if self._result is None:
            reports = [future.result() for future in self._futures]
            worker_cpu = 0.0
            for report in reports:
                worker_cpu += report.cpu_seconds - self._worker_cpu.get(report.pid, 0.0)
                self._worker_cpu[report.pid] = report.cpu_seconds
            by_seed = {r.seed: r for report in reports for r in report.episodes}
            self._result = _eval_result([by_seed[s] for s in self._seeds],
                                        max(report.ended for report in reports) - self._started,
                                        self._caller_cpu + worker_cpu)
        return self._result


class Evaluator:
    """Closed-loop evaluation of one run's policy on its suite's task (the Suite object itself, so a
    custom suite config is evaluated as it was trained), on the run seed's evaluation episodes."""

    def __init__(self, config: RunConfig, suite: Suite, task: str, context, seed: int, run_dir: RunDir,
                 execution: Execution = SYNC, device: str = "cpu"):
        self.config = config
        self.device = str(device)  # the policy copies of the workers run here
        self.suite = suite
        self.execution = execution
        self.task = task
        self.context = context
        self.seed = seed
        self.run_dir = run_dir
        self.workers = max(1, config.eval.workers)
        self._pool: ProcessPoolExecutor | None = None
        self._local_envs: list = []  # the in-process path's envs (one worker)
        self._worker_cpu_seconds: dict[int, float] = {}  # per worker pid, its CPU seconds at its last report
        self._in_flight: PendingEvaluation | None = None

    def seeds(self, episodes: int) -> list[int]:
        return [seeding.eval_episode_seed(self.seed, i) for i in range(episodes)]

    def layouts(self, episodes: int | None = None) -> list[Layout]:
        """The task object's initial position in each evaluation episode (a layout is a function of
        its seed: read off a reset of an env that does not render); empty where the suite names none."""
        env = self.suite.make_env(self.task, render=False)
        try:
            layouts = []
            for seed in self.seeds(self.config.eval.episodes if episodes is None else episodes):
                position = self.suite.task_object_position(self.task, env.reset(seed)["state"])
                if position is None:
                    return []
                layouts.append(Layout(seed, tuple(float(x) for x in position)))
            return layouts
        finally:
            env.close()

    def evaluate(self, policy, episodes: int | None = None, video_dir: Path | None = None) -> EvalResult:
        """Roll out `policy` (its current weights) on the first `episodes` evaluation seeds."""
        return self.submit(policy, episodes, video_dir).result()

    def submit(self, policy, episodes: int | None = None, video_dir: Path | None = None) -> PendingEvaluation:
        """Start the evaluation of `policy`'s current weights. Under `eval.overlap` it returns at once
        while the worker processes roll out (a pool of one where `eval.workers` is 1): the caller may
        go on training. Otherwise it returns once the evaluation has ended. One evaluation at a time:
        an earlier one's `result()` is taken before the next is submitted (the workers read one
        weights file)."""
        import torch

        seeds = self.seeds(self.config.eval.episodes if episodes is None else episodes)
        if not seeds:
            raise ValueError("an evaluation needs at least one episode")
        if self._in_flight is not None and not self._in_flight.done():
            raise RuntimeError("an evaluation is still running: take its result() before submitting another")
        videos = self.config.eval.videos if video_dir else 0
        video = str(video_dir) if video_dir else None
        started, wall_started, cpu_started = time.perf_counter(), time.time(), time.process_time()
        if self.workers == 1 and not self.config.eval.overlap:
            was_training = policy.training
            policy.eval()
            try:
                envs = _grow(self._local_envs, min(self.config.eval.batch, len(seeds)), self.config, self.suite,
                             self.task)
                results = _run_episodes(envs, policy, self.config, seeds, video, videos, self.execution, self.device)
            finally:
                policy.train(was_training)
            return PendingEvaluation.finished(_eval_result(results, time.perf_counter() - started,
                                                           time.process_time() - cpu_started))
        weights = self.run_dir.eval_weights
        state = {key: value.detach().cpu() for key, value in policy.state_dict().items()}
        write_atomic(weights, lambda tmp: torch.save(state, tmp))
        if self._pool is None:
            threads = max(1, (os.cpu_count() or 1) // self.workers)
            egl = [egl_device_for_worker(i) for i in range(self.workers)] if self.device != "cpu" else []
            self._pool = ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"),
                                             initializer=_worker_setup, initargs=(threads, egl))
        shares = [seeds[i::self.workers] for i in range(self.workers) if seeds[i::self.workers]]
        futures = [self._pool.submit(_worker_evaluate, self.config, self.suite, self.task, self.context,
                                     str(weights), share, video if i == 0 else None, videos, self.execution,
                                     self.device)
                   for i, share in enumerate(shares)]
        self._in_flight = PendingEvaluation(futures, seeds, wall_started, time.process_time() - cpu_started,
                                            self._worker_cpu_seconds)
        if not self.config.eval.overlap:  # the caller waits, as training does between epochs by default
            self._in_flight.result()
        return self._in_flight

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None
            self._worker_cpu_seconds = {}  # a later pool's workers may reuse these pids
        for env in self._local_envs:
            env.close()
        self._local_envs = []
