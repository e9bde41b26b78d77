"""`harness run` as a job grid: (suite, task, policy or variant, seed, budget) -> jobs with stable
keys, demo collection first (one job per dataset), then training jobs; a dry run describes it.

A training job's key is its resolved-config hash and its dataset's key, so the same job has the same
key on any machine; a collection job's key is its demo store's path under the data root. Jobs know
nothing of the backend that runs them (harness.jobs.backends).
"""

from __future__ import annotations

import math
import statistics
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.budgets import RunConfig
from harness.errors import HarnessError
from harness.jobs.runner import demo_path, held_out_config
from harness.locks import Lock
from harness.provenance import REPO_ROOT
from harness.runs import RunDir, RunIdentity, finished_records, work_cost
from harness.suites.base import Suite

# Mean frames of an expert demonstration when no demo store is cached yet (Meta-World's scripted
# experts finish in 50-130 steps; the cost estimate of a dry run only).
FRAMES_PER_DEMO_GUESS = 100
# The dry run lists each run underway (running elsewhere, or to resume) up to this many.
UNDERWAY_LISTED = 20


@dataclass(frozen=True)
class CollectJob:
    suite: Suite
    task: str
    config: RunConfig  # image size, demo count and seed, camera: what names the store

    def path(self, data_root: Path) -> Path:
        return demo_path(data_root, self.suite, self.task, self.config)

    def key(self, data_root: Path) -> str:
        return str(self.path(data_root).relative_to(data_root))


@dataclass(frozen=True)
class TrainJob:
    suite: Suite
    task: str
    config: RunConfig
    seed: int

    @property
    def identity(self) -> RunIdentity:
        return RunIdentity(self.suite.name, self.task, self.config.policy, self.config.budget, self.seed)

    @property
    def collect(self) -> CollectJob:
        return CollectJob(self.suite, self.task, self.config)

    @property
    def collect_held_out(self) -> CollectJob | None:
        """The held-out demos its vision-reliance probe reads (None without a probe)."""
        config = held_out_config(self.config)
        return None if config is None else CollectJob(self.suite, self.task, config)

    def key(self, data_root: Path) -> str:
        return f"{self.config.hash()}:{self.collect.key(data_root)}"


@dataclass
class Grid:
    train: list[TrainJob]
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (what, why)

    def collect_jobs(self, data_root: Path) -> list[CollectJob]:
        """One per dataset, in the order the training jobs need them."""
        unique: dict[str, CollectJob] = {}
        for job in self.train:
            for collect in (job.collect, job.collect_held_out):
                if collect is not None:
                    unique.setdefault(collect.key(data_root), collect)
        return list(unique.values())


@dataclass(frozen=True)
class JobState:
    """Where a training job stands in a results root, as the runner would find it."""

    # done | running (its lock held by a live process) | resume (an unfinished run with a checkpoint) | new
    # | other-config (a run of another config that the runner refuses to overwrite without --restart)
    kind: str
    checkpointed: bool = False
    epoch: int | None = None  # the checkpoint's epoch (running, resume); None where it cannot be told
    epochs: int = 0  # the budget's epochs
    holder: str = ""  # the lock's holder (running)

    @property
    def left(self) -> float:
        """The share of the job's work still to do (its evaluations spread over its epochs)."""
        if self.kind == "done":
            return 0.0
        if not self.epoch or not self.epochs:  # no checkpoint, or its epoch unknown
            return 1.0
        return min(1.0, max(0.0, 1.0 - self.epoch / self.epochs))

    @property
    def progress(self) -> str:
        if not self.checkpointed:
            return "no checkpoint yet"
        if self.epoch is None:
            return "checkpointed (epoch unknown: its train.jsonl is unreadable; the run resumes from the " \
                   "checkpoint all the same)"
        return f"checkpointed at epoch {self.epoch} of {self.epochs}"


def job_state(job: TrainJob, out_root: Path) -> JobState:
    run_dir = RunDir.of(out_root, job.identity)
    lock = Lock(run_dir.lock)
    # Before the record: a run holds its lock while it collects its demos, before it writes one.
    running = lock.is_held_elsewhere()
    try:
        record = run_dir.record()
    except Exception:  # noqa: BLE001 - an unreadable record is reported by the run itself
        record = None
    checkpointed = run_dir.checkpoint.exists()
    same_config = record is not None and record.config_hash == job.config.hash()
    if record is not None and not same_config and (record.status == "complete" or checkpointed):
        return JobState("other-config")  # as harness.jobs.runner._prepare_run_dir refuses it
    if same_config and record.status == "complete":
        return JobState("done")
    # The runner would train it: from its checkpoint under this config, else afresh.
    resumable = same_config and checkpointed
    epoch = _checkpoint_epoch(run_dir) if resumable else None
    if running:
        return JobState("running", resumable, epoch, job.config.train.epochs, lock.holder())
    return JobState("resume", True, epoch, job.config.train.epochs) if resumable else JobState("new")


def _checkpoint_epoch(run_dir: RunDir) -> int | None:
    """The checkpoint's epoch without loading it: train.jsonl is rewritten with every checkpoint, so
    its last row is the checkpoint's epoch. None where the log cannot be read."""
    try:
        rows = run_dir.epochs()
    except (HarnessError, ValueError, OSError):
        return None
    return rows[-1].epoch if rows else 0


@dataclass(frozen=True)
class CostEstimate:
    steps: int  # optimiser steps of one run: the mean over the policy's jobs at the budget
    steps_range: tuple[int, int]  # the fewest and the most of one job (suites' demos differ in length)
    steps_guessed: bool  # from FRAMES_PER_DEMO_GUESS: the demos are not collected yet and their length varies
    seconds: float | None  # wall seconds of one run, from measured runs of the policy at the budget
    source: str


# The repository's committed run records: where a results root has no finished run of a policy at a
# budget yet (a fresh clone), the dry run's estimate falls back on these, and says so.
COMMITTED_RUNS = REPO_ROOT / "results" / "runs"


def measured_seconds_per_step(root: Path) -> dict[tuple[str, str], list[float]]:
    """Per (policy, budget), the wall seconds per optimiser step of each finished run under `root`
    (its work over every session where known, harness.runs.work_cost, else its last session over the
    steps of that session)."""
    measured: dict[tuple[str, str], list[float]] = defaultdict(list)
    for record, _ in finished_records(root) if Path(root).exists() else []:
        timings = record.timings
        if timings is not None and timings.steps:
            wall, _ = work_cost(record)
            seconds, steps = wall, timings.steps
            if wall is None:  # a resumed run's last session trained only the epochs after its checkpoint
                resumed_at = record.resumed_at_epochs[-1] if record.resumed_at_epochs else 0
                seconds = timings.seconds_this_session
                steps = timings.steps * (1 - resumed_at / record.config.train.epochs)
            if steps > 0:
                measured[(record.identity.policy, record.identity.budget)].append(seconds / steps)
    return measured


def estimate_costs(grid: Grid, out_root: Path, data_root: Path) -> dict[tuple[str, str], CostEstimate]:
    """Per (policy, budget): optimiser steps from the budget (epochs x batches of the demos) and wall
    seconds per run from this results root's finished runs of that policy and budget, else from the
    repository's committed records of them, if any."""
    here = measured_seconds_per_step(out_root)
    committed = measured_seconds_per_step(COMMITTED_RUNS) if Path(out_root).resolve() != COMMITTED_RUNS else {}
    steps_of: dict[tuple[str, str], list[int]] = defaultdict(list)
    guessed_of: dict[tuple[str, str], bool] = defaultdict(bool)
    for job in grid.train:
        key = (job.config.policy, job.config.budget)
        cached = _cached_frames(job.collect.path(data_root))
        # Where every episode runs to its cap (success scored at the last step), a demo's length is known.
        full_length = job.suite.config.success_rule == "final"
        frames = cached or job.config.demos * (job.suite.episode_cap(job.task) if full_length
                                               else FRAMES_PER_DEMO_GUESS)
        guessed_of[key] |= not cached and not full_length
        steps_of[key].append(job.config.train.epochs * math.ceil(frames / job.config.train.batch_size))
    estimates = {}
    for key, job_steps in steps_of.items():
        steps, guessed, span = round(statistics.mean(job_steps)), guessed_of[key], (min(job_steps), max(job_steps))
        if here.get(key):
            estimates[key] = CostEstimate(steps, span, guessed, steps * statistics.median(here[key]),
                                          f"{len(here[key])} finished run(s) here")
        elif committed.get(key):
            source = f"{len(committed[key])} committed run(s) in results/runs, measured where they ran"
            estimates[key] = CostEstimate(steps, span, guessed, steps * statistics.median(committed[key]), source)
        else:
            estimates[key] = CostEstimate(steps, span, guessed, None,
                                          "no finished run of this policy at this budget yet")
    return estimates


def _cached_frames(path: Path) -> int | None:
    if not path.exists():
        return None
    from harness.data.demo_store import DemoDataset

    try:
        return DemoDataset(path).n_frames
    except Exception:  # noqa: BLE001 - a broken store is the collection job's business
        return None


def describe(grid: Grid, out_root: Path, data_root: Path, gpus_per_job: float) -> list[str]:
    """The dry run's lines: job counts, states (with each unfinished run's checkpointed epoch),
    skipped entries, cost per job and in all (a resumed job's share still to do; a job running in
    another process apart, since this command would skip it)."""
    states = [job_state(job, out_root) for job in grid.train]
    collect = grid.collect_jobs(data_root)
    to_collect = sum(not job.path(data_root).exists() for job in collect)
    counts = {kind: sum(state.kind == kind for state in states)
              for kind in ("done", "running", "resume", "new", "other-config")}
    lines = [f"{len(grid.train)} training jobs ({counts['done']} done, {counts['running']} running in another process, "
             f"{counts['resume']} to resume, {counts['new']} new, {counts['other-config']} held by another config); "
             f"{len(collect)} datasets ({to_collect} to collect)"]
    underway = [(job, state) for job, state in zip(grid.train, states, strict=True)
                if state.kind in ("running", "resume")]
    for job, state in underway[:UNDERWAY_LISTED]:
        where = f" ({state.holder})" if state.kind == "running" else ""
        lines.append(f"  {state.kind}: {job.identity.relative_path}{where}, {state.progress}")
    if len(underway) > UNDERWAY_LISTED:
        lines.append(f"  (+{len(underway) - UNDERWAY_LISTED} more running or to resume)")
    lines += [f"skipped: {what}: {why}" for what, why in grid.skipped]
    costs = estimate_costs(grid, out_root, data_root)
    to_run: dict[tuple[str, str], list[float]] = defaultdict(list)  # each job's share of work left
    running_left: dict[tuple[str, str], list[float]] = defaultdict(list)
    for job, state in zip(grid.train, states, strict=True):
        if state.kind != "done":
            key = (job.config.policy, job.config.budget)
            (running_left if state.kind == "running" else to_run)[key].append(state.left)
    total_seconds, running_seconds, unknown = 0.0, 0.0, []
    for (policy, budget), cost in costs.items():
        shares = to_run.get((policy, budget), [])
        jobs, resumed = len(shares), sum(0 < share < 1 for share in shares)
        per_job = f"{cost.seconds / 3600:.2f} h" if cost.seconds is not None else "unmeasured"
        low, high = cost.steps_range
        steps = f"{cost.steps:,} steps each" if low == high else f"{low:,}-{high:,} steps a job (mean {cost.steps:,})"
        if cost.steps_guessed:
            steps = f"~{steps} (guessing {FRAMES_PER_DEMO_GUESS} frames a demo until its demos exist)"
        partly = f" ({resumed} partly done: {sum(shares):.2f} jobs' worth left)" if resumed else ""
        lines.append(f"  {policy} @ {budget}: {jobs} job(s) to run{partly}, {steps}, {per_job} each ({cost.source})")
        if cost.seconds is None:
            unknown.append(policy)
        else:
            total_seconds += sum(shares) * cost.seconds
            running_seconds += sum(running_left.get((policy, budget), [])) * cost.seconds
    def resource(seconds: float) -> str:
        hours = seconds / 3600
        return f"{hours * gpus_per_job:.1f} GPU-hours" if gpus_per_job else f"{hours:.1f} hours of one machine"

    measured = sorted(set(p for p, _ in costs) - set(unknown))
    parts = [f"estimated: {resource(total_seconds)} for {', '.join(measured)}"] if measured \
        else ["estimated: no time estimate yet"]
    if running_seconds:
        parts.append(f"{resource(running_seconds)} left of the runs in another process")
    if unknown:
        parts.append(f"unmeasured: {', '.join(sorted(set(unknown)))} (one finished run of each at this budget, or "
                     "bench/gpu_check.py's step time, gives it)")
    lines.append("; ".join(parts))
    return lines


def summary(grid: Grid, outcomes: dict[str, Any], out_root: Path) -> list[str]:
    """The final lines of a grid: how many ran, failed, were skipped, and where failed runs' logs are."""
    def jobs_with(status: str) -> list[TrainJob]:
        return [job for job in grid.train if outcomes.get(str(job.identity), ("",))[0] == status]

    failed, skipped = jobs_with("failed"), jobs_with("skipped")
    finished = len(grid.train) - len(failed) - len(skipped)
    lines = [f"grid: {finished} of {len(grid.train)} jobs finished, {len(failed)} failed"
             + (f", {len(skipped)} skipped (held by another live process; run again when it ends)" if skipped else "")]
    for job in failed:
        record = RunDir.of(out_root, job.identity).record_path
        # A run that failed before it began (its demos) has no record: its message says why.
        lines.append(f"  failed: {record} (error and traceback inside)" if record.exists()
                     else f"  failed: {record.parent}: {outcomes[str(job.identity)][1]}")
    return lines
