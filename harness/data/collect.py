"""Demonstration collection: roll the expert out, keep only successful episodes, record the
expert's success rate over every attempt (the common protocol of DP3 and H3DP)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from tqdm import tqdm

from harness import provenance, registry, seeding
from harness.budgets import native_image_size
from harness.data.demo_store import DemoWriter, check_output_dir
from harness.errors import HarnessError
from harness.suites.base import Suite
from harness.suites.rollout import run_episode

# Every observation key the env returns is recorded: rgb, depth, proprio, state and, for suites
# with a point-cloud spec, point_cloud_<variant>.

@dataclass
class ExpertStats:
    task: str
    successes: int
    attempts: int
    expert: str = ""  # what the expert is, as its `summary` says (an RL expert: algorithm, steps, size)

    @property
    def success_rate(self) -> float:
        return self.successes / self.attempts if self.attempts else 0.0


@dataclass
class CollectResult:
    out: Path
    stats: ExpertStats
    content_hash: str
    frames: int
    seconds: float

    def summary_line(self) -> str:
        s = self.stats
        return (f"expert success {100 * s.success_rate:.1f}% ({s.successes}/{s.attempts} attempts); "
                f"dataset hash {self.content_hash}")


def store_attrs(suite: Suite, task: str, env, image_size: tuple[int, int], **source) -> dict:
    """What every demo store records of how it was made; `source` says where its episodes came from
    (an expert and its seeds, or an imported file)."""
    return {
        "suite": suite.name, "task": task, "simulator_versions": suite.versions(),
        "simulator_options": suite.config.simulator_options, **source,
        "image_size": list(image_size), "max_episode_steps": env.max_episode_steps,
        "shadows": suite.config.shadows, "point_cloud": suite.config.point_cloud,
        "provenance": provenance.environment(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def outcome_attrs(env, successes: int, attempts: int) -> dict:
    """Recorded when a store is committed: the camera and renderer it was rendered with and the
    source's success."""
    camera_model = env.camera_model()
    return {"camera": camera_model.to_dict() if camera_model else None, "renderer": env.renderer_info(),
            "expert_successes": successes,
            "expert_attempts": attempts, "expert_success_rate": successes / attempts}


def make_expert(suite: Suite, expert_name: str | None, task: str):
    name = expert_name or suite.config.expert
    expert_cls = registry.get("experts", name)
    if suite.config.simulator not in getattr(expert_cls, "suites", (suite.config.simulator,)):
        raise HarnessError(f"expert {name!r} does not support suite {suite.name!r}")
    # An expert that builds envs of its own (a motion planner's twin) is built as this suite's.
    extra = {"suite_config": suite.config} if getattr(expert_cls, "needs_suite_config", False) else {}
    return name, expert_cls(task, **extra)


@dataclass(frozen=True)
class MeasuredSuccess:
    """An expert's success as it was measured: `successes` of `episodes` (an RL expert's selection)."""

    successes: int
    episodes: int


# Collection gives up once an expert of the measured success would have fallen short of the demos asked
# for less often than once in a thousand collections, planned with its success's lower 95% bound.
SHORTFALL_PROBABILITY = 1e-3
CONFIDENCE = 0.95
# An expert without a measured success (scripted, motion-planned) gets this many attempts per demo.
ATTEMPTS_PER_DEMO = 4
# Below this measured success, each attempt first runs without rendering and only those that succeed are
# run again rendered: physics does not depend on rendering, and a rendered Adroit attempt at 84x84 costs
# ~5x a physics-only one, so Pen's expert (11% here) collects 4.9x faster (bench/collect_screening.py);
# above one half the saving is small, and every such store keeps the one rendered pass it had.
SCREEN_BELOW_SUCCESS = 0.5


def screens_attempts(measured: MeasuredSuccess | None) -> bool:
    """Whether collection screens attempts without rendering: for an expert whose measured success is
    below SCREEN_BELOW_SUCCESS (an RL expert far from the paper's, Pen's)."""
    return measured is not None and measured.successes < SCREEN_BELOW_SUCCESS * measured.episodes


def attempts_allowed(demos: int, measured: MeasuredSuccess | None) -> int:
    """The attempts a collection of `demos` demos may make: ATTEMPTS_PER_DEMO per demo, or for an expert
    with a measured success the smallest n with P(Binomial(n, p) < demos) < SHORTFALL_PROBABILITY where
    p is that success's one-sided lower CONFIDENCE bound (Clopper-Pearson): an RL expert's success is the
    best of several noisy measurements, which runs high (Door: 90% selected, 87.5% on 200 unseen layouts).
    30 demos: 120 attempts for 47/50 (p = 0.85), 1,228 for 5/50 (p = 0.040). One HarnessError, before
    any simulator work, for 0 successes or a plan beyond a demo seed's EPISODES_PER_SEED episodes."""
    floor = ATTEMPTS_PER_DEMO * demos
    if measured is None:
        return floor
    if measured.successes <= 0:
        raise HarnessError(f"the expert's measured success is 0/{measured.episodes}: it cannot collect "
                           "demonstrations")
    p = success_lower_bound(measured)

    def enough(n: int) -> bool:
        return _fewer_than(demos, n, p) < SHORTFALL_PROBABILITY

    high = floor  # at least `demos`
    while not enough(high):
        if high >= seeding.EPISODES_PER_SEED:
            raise HarnessError(f"the expert's measured success, {measured.successes}/{measured.episodes} (at "
                               f"least {100 * p:.2g}% at {CONFIDENCE:.0%} confidence), would need more than "
                               f"{seeding.EPISODES_PER_SEED:,} attempts for {demos} demos")
        high = min(2 * high, seeding.EPISODES_PER_SEED)
    low = demos - 1  # not enough: fewer attempts than demos never suffice
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if enough(middle) else (middle, high)
    return max(floor, high)


def success_lower_bound(measured: MeasuredSuccess) -> float:
    """The one-sided lower CONFIDENCE bound of a binomial success rate (Clopper-Pearson): the p at which
    `successes` or more of `episodes` happen with probability 1 - CONFIDENCE."""
    alpha, k, n = 1.0 - CONFIDENCE, measured.successes, measured.episodes
    if k >= n:
        return alpha ** (1.0 / n)
    low, high = 0.0, k / n
    for _ in range(60):  # bisection: P(X >= k) rises with p
        middle = (low + high) / 2
        low, high = (middle, high) if 1.0 - _fewer_than(k, n, middle) < alpha else (low, middle)
    return low


def _fewer_than(k: int, n: int, p: float) -> float:
    """P(Binomial(n, p) < k) for 0 < p < 1, summed in log space (n reaches thousands for a weak expert)."""
    log_p, log_q = math.log(p), math.log1p(-p)
    terms = (math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) + i * log_p + (n - i) * log_q
             for i in range(k))
    return sum(math.exp(term) for term in terms)


def _close(expert) -> None:
    """Experts that hold simulators of their own (a motion planner's twin env) free them here."""
    close = getattr(expert, "close", None)
    if close is not None:
        close()


def _succeeds(env, expert, episode_seed: int) -> bool:
    expert.reset(seed=episode_seed)
    return run_episode(env, expert.act, episode_seed).success


def collect(suite: Suite, task: str, episodes: int, seed: int, out: Path, *, expert_name: str | None = None,
            overwrite: bool = False, image_size: tuple[int, int] | None = None, camera: str | None = None,
            max_attempts: int | None = None, screen: bool | None = None, progress: bool = True) -> CollectResult:
    """Keep the first `episodes` successful episodes of demo seed `seed`'s layouts. `screen` (default: by
    the expert's measured success, `screens_attempts`) runs each attempt without rendering first; the
    rendered pass decides what is kept, so a store is the same with or without it (tested)."""
    suite.check_task(task)
    if episodes < 1:
        raise HarnessError(f"--episodes must be at least 1, got {episodes}")
    check_output_dir(out, overwrite)  # fail before any simulator work
    name, expert = make_expert(suite, expert_name, task)
    # An RL expert carries the success it was selected with; scripted experts measure none.
    measured: MeasuredSuccess | None = getattr(expert, "measured_success", None)
    try:
        max_attempts = max_attempts or attempts_allowed(episodes, measured)
    except HarnessError as exc:
        _close(expert)
        raise HarnessError(f"expert {name!r} on {task}: {exc}") from exc
    started = time.perf_counter()
    image_size = tuple(image_size or native_image_size(suite.name))
    env = suite.make_env(task, image_size=image_size, camera=camera)
    screen_env = None
    attrs = store_attrs(suite, task, env, image_size, expert=name, expert_kind=getattr(expert, "kind", "unknown"),
                        seed=seed, episode_seed_scheme=f"demo_episode_seed(seed, i) = seed * "
                                                       f"{seeding.EPISODES_PER_SEED} + i")
    stats = ExpertStats(task, 0, 0)
    try:
        if screens_attempts(measured) if screen is None else screen:
            screen_env = suite.make_env(task, render=False)
        with DemoWriter(out, attrs, overwrite=overwrite) as writer, \
                tqdm(total=episodes, desc=f"collect {task}", unit="demo", disable=not progress) as bar:
            while writer.n_episodes < episodes:
                if stats.attempts >= max_attempts:
                    expected = ("" if measured is None else
                                f" (its measured {measured.successes}/{measured.episodes} allowed them)")
                    raise HarnessError(f"expert {name!r} succeeded in only {stats.successes}/{stats.attempts} "
                                       f"attempts on {task}{expected}; fewer than the {episodes} demos asked for")
                episode_seed = seeding.demo_episode_seed(seed, stats.attempts)
                stats.attempts += 1
                episode = None
                if screen_env is None or _succeeds(screen_env, expert, episode_seed):
                    expert.reset(seed=episode_seed)
                    episode = run_episode(env, expert.act, episode_seed, record=env.observation_keys)
                if episode is not None and episode.success:
                    stats.successes += 1
                    writer.add_episode(episode.arrays(), episode_seed)
                    bar.update(1)
                bar.set_postfix(attempts=stats.attempts, success=f"{100 * stats.success_rate:.0f}%")
            content_hash = writer.commit(outcome_attrs(env, stats.successes, stats.attempts))
            frames = writer.n_frames
    finally:
        env.close()
        if screen_env is not None:
            screen_env.close()
        _close(expert)
    return CollectResult(out, stats, content_hash, frames, time.perf_counter() - started)


def expert_success(suite: Suite, task: str, attempts: int, seed: int, *, expert_name: str | None = None) -> ExpertStats:
    """Success of the expert over `attempts` episodes without rendering (physics only: same
    outcomes as collection, which renders but never feeds images to the expert)."""
    suite.check_task(task)
    name, expert = make_expert(suite, expert_name, task)
    env = suite.make_env(task, render=False)
    stats = ExpertStats(task, 0, 0, getattr(expert, "summary", getattr(expert, "kind", name)))
    try:
        for index in range(attempts):
            stats.attempts += 1
            stats.successes += int(_succeeds(env, expert, seeding.demo_episode_seed(seed, index)))
    finally:
        env.close()
        _close(expert)
    return stats
