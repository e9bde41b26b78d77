"""`harness run` and `harness train`: demos (cached) -> training -> evaluation -> results store.

One function per (suite, task, policy, seed, budget) run; a completed run with the same config
is skipped, an interrupted one resumes from its `latest` checkpoint, a failed one records its error.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from harness import provenance
from harness.atomic import now, remove_stale_temps, write_atomic
from harness.budgets import RunConfig
from harness.data.collect import collect
from harness.data.demo_store import DemoDataset
from harness.data.sampler import WindowSampler, compute_stats
from harness.devices import device_name
from harness.errors import HarnessError
from harness.evaluate.metrics import top_k_phrase, top_k_success
from harness.locks import Lock
from harness.runs import (
    CurvePoint,
    DatasetRef,
    Evaluation,
    Layouts,
    RunDir,
    RunIdentity,
    RunMetrics,
    RunRecord,
    RunTimings,
    stored_dataset_path,
)
from harness.suites.base import Suite

# Datasets up to this size are decoded into RAM for training; larger ones are read lazily.
IN_MEMORY_BYTES = 4 * 1024**3


# Bumped when collection records new keys, so cached stores of an older layout are not reused.
DATASET_LAYOUT = "rgbd-pc"


def demo_path(data_root: Path, suite: Suite, task: str, config: RunConfig) -> Path:
    h, w = config.image_size
    camera = f"{config.camera}_" if config.camera else ""  # the suite's default camera keeps the plain name
    name = f"{camera}{h}x{w}_n{config.demos}_seed{config.demo_seed}_{DATASET_LAYOUT}.zarr"
    return Path(data_root) / suite.name / task / name


def ensure_demos(suite: Suite, task: str, config: RunConfig, data_root: Path, progress: bool,
                 verify: bool = True) -> tuple[DemoDataset, bool]:
    """The run's demonstrations, collected once per (task, size, count, seed) and reused; verified
    against their content hash unless `verify` is off. Collection holds the store's lock, so a
    second process waits for the first one's store instead of collecting it again."""
    path = demo_path(data_root, suite, task, config)
    remove_stale_temps(path.parent)
    lock = Lock(path.parent / f".{path.name}.lock")
    lock.acquire(wait=True, on_wait=lambda holder: print(f"{task}: waiting for {holder} to finish {path}"))
    try:
        if not path.exists():
            result = collect(suite, task, config.demos, config.demo_seed, path, image_size=tuple(config.image_size),
                             camera=config.camera, progress=progress)
            print(f"{task}: {result.summary_line()}")
            return DemoDataset(path), True  # its hash was computed from the data just written
    finally:
        lock.release()
    dataset = DemoDataset(path)
    if verify:
        dataset.verify()
    return dataset, verify


def held_out_config(config: RunConfig) -> RunConfig | None:
    """The config that names the vision probe's held-out demo store (its count and seed block)."""
    probe = config.vision_probe
    if probe is None:
        return None
    return dataclasses.replace(config, demos=probe.demos, demo_seed=probe.demo_seed, vision_probe=None)


def vision_probe(suite: Suite, task: str, config: RunConfig, policy, run_dir: RunDir, data_root: Path,
                 progress: bool, verify: bool, device) -> tuple[Callable, DatasetRef]:
    """The run's vision-reliance probe: held-out demos of the task (collected once, like the training
    demos, from the probe's own seed block) and the measurement on their fixed windows."""
    from harness.evaluate.vision import HeldOutWindows, measure

    probe = config.vision_probe
    held_out, verified = ensure_demos(suite, task, held_out_config(config), data_root, progress, verify)
    windows = HeldOutWindows.from_dataset(held_out, config.horizons, policy.obs_keys, probe)

    def measure_vision(weights, epoch: int, step: int):
        return measure(weights, windows, probe, epoch, step, device)

    return measure_vision, dataset_ref(run_dir, held_out, verified)


def layouts(suite: Suite, task: str, dataset: DemoDataset, evaluator) -> Layouts | None:
    """The evaluation episodes' object positions beside the training demonstrations' mean and std
    (their first frames'); None where the suite names no task object or the store holds no states."""
    import numpy as np

    if "state" not in dataset.arrays:  # a store without simulator states (an import of actions alone)
        return None
    starts = [dataset.episode_bounds(e)[0] for e in range(dataset.n_episodes)]
    demos = [suite.task_object_position(task, dataset.read("state", s, s + 1)[0]) for s in starts]
    if any(position is None for position in demos):
        return None
    demos = np.stack(demos)
    return Layouts(tuple(demos.mean(0).tolist()), tuple(demos.std(0).tolist()), tuple(evaluator.layouts()))


def dataset_ref(run_dir: RunDir, dataset: DemoDataset, verified: bool) -> DatasetRef:
    """A demo store as a record names it: its path relative to the results root (stored_dataset_path)."""
    return DatasetRef(stored_dataset_path(run_dir, dataset.path), dataset.content_hash, dataset.n_episodes,
                      dataset.n_frames, dataset.attrs.get("expert_success_rate"), verified)


def config_differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    """`key: old -> new` for every leaf that differs between two config dicts."""
    lines = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key, "(absent)"), new.get(key, "(absent)")
        if isinstance(a, dict) and isinstance(b, dict):
            lines += config_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            lines.append(f"{prefix}{key}: {a} -> {b}")
    return lines


def _prepare_run_dir(run_dir: RunDir, config: RunConfig, restart: bool) -> RunRecord | None:
    """Under the run's lock: the previous record to continue, after checking that its config is
    this one (or wiping the run with `restart`). Returns None for a fresh start."""
    remove_stale_temps(run_dir.path)
    if restart:  # before reading the record: --restart also clears an unreadable one
        # Everything of the old weights goes: their re-evaluations and analyses too (an export would
        # otherwise carry them beside the new record), their videos and the evaluation workers' copy.
        existing = [p for p in (run_dir.checkpoint, run_dir.weights, run_dir.eval_weights, *run_dir.record_files(),
                                run_dir.videos, run_dir.analysis) if p.exists()]
        for path in existing:
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()
        if existing:
            print(f"restart {run_dir.path}: previous checkpoint, weights, record, logs, re-evaluations, analyses "
                  "and videos removed")
        return None
    previous = run_dir.record()
    if previous is None:
        return None
    if previous.config_hash != config.hash():
        if previous.status != "complete" and not run_dir.checkpoint.exists():
            return None  # nothing was trained under the old config: start afresh
        changed = config_differences(previous.config.to_dict(), config.to_dict())
        raise HarnessError(f"{run_dir.path} holds a {previous.status} run under another config "
                           f"({'; '.join(changed) or 'hash ' + previous.config_hash}); re-run with --restart to "
                           "start it afresh, or use another --out")
    if previous.status in ("running", "interrupted"):
        where = ("from its checkpoint" if run_dir.checkpoint.exists()
                 else "afresh (it stopped before its first checkpoint)")
        print(f"resume {run_dir.path} {where}: it was interrupted (status {previous.status!r}, no live process "
              "holds it)")
    return previous


def policy_metrics(eval_history: list[Evaluation], protocol_k: int, top_k: int | None = None) -> RunMetrics:
    """The RunRecord's metrics from the trainer's evaluation history; `top_k` None is the suite's
    protocol k."""
    k = top_k or protocol_k
    rates = [row.success_rate for row in eval_history if row.epoch > 0]
    untrained = [row.success_rate for row in eval_history if row.epoch == 0]
    return RunMetrics(k, top_k_success(rates, k) if rates else None, rates[-1] if rates else None,
                      untrained[0] if untrained else None,
                      tuple(CurvePoint(row.epoch, row.success_rate) for row in eval_history))


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its children already reaped (a run's
    evaluation workers, once its evaluator is closed): what a run costs whatever else shares the
    machine, where its wall time does not."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def run_one(suite: Suite, task: str, config: RunConfig, seed: int, out_root: Path, data_root: Path,
            progress: bool = True, logger: str = "none", restart: bool = False,
            verify: bool = True, device: str = "auto") -> RunRecord | None:
    """One run under its directory's lock; None when another live process holds that lock."""
    from harness.devices import resolve_device

    torch_device = resolve_device(device)  # CUDA asked where there is none: one error, before any work
    suite.check_task(task)
    identity = RunIdentity(suite.name, task, config.policy, config.budget, seed)
    run_dir = RunDir.of(out_root, identity)
    lock = Lock(run_dir.lock)
    if not lock.acquire(wait=False):
        print(f"skip {run_dir.path} (in use by {lock.holder()})")
        return None
    try:
        return _run_locked(suite, task, config, identity, run_dir, Path(data_root), progress, logger, restart, verify,
                           torch_device)
    except OSError as exc:  # a full disk or a read-only folder outside the training itself (the record, the demos)
        raise HarnessError(f"run {run_dir.path}: cannot write {exc.filename or 'a file'} ({exc.strerror or exc})") \
            from exc
    finally:
        lock.release()


def _record_stop(mark, record: RunRecord, exc: BaseException) -> str:
    """`mark(record, exc)` (RunDir.mark_failed or mark_interrupted); when the record itself cannot be
    written (the disk that failed the run is full), the words that say so: the old record stays, still
    `running`, and the next run of it resumes it as interrupted."""
    try:
        mark(record, exc)
    except OSError as write_error:
        return (f"; its record could not be updated ({write_error.strerror or write_error}): the next run of it "
                "resumes it as interrupted")
    return ""


def _run_locked(suite: Suite, task: str, config: RunConfig, identity: RunIdentity, run_dir: RunDir,
                data_root: Path, progress: bool, logger: str, restart: bool, verify: bool, device) -> RunRecord:
    import torch

    from harness.evaluate.evaluator import Evaluator, PendingEvaluation
    from harness.policy_factory import build_policy, policy_context_for, policy_source_hash
    from harness.train.loggers import open_logger
    from harness.train.trainer import Trainer, seed_everything

    seed, config_hash = identity.seed, config.hash()
    previous = _prepare_run_dir(run_dir, config, restart)
    if previous is not None and previous.status == "complete":
        print(f"skip {run_dir.path} (complete)")
        return previous
    dataset, verified = ensure_demos(suite, task, config, data_root, progress, verify)
    record = RunRecord(
        identity=identity, group=suite.group_of(task), config=config, config_hash=config_hash,
        dataset=dataset_ref(run_dir, dataset, verified),
        suite_config=suite.config, simulator_versions=suite.versions(),
        **provenance.environment(), started=previous.started if previous else now(),
        resumed_at_epochs=list(previous.resumed_at_epochs) if previous else [],
        device=str(device), device_name=device_name(device), precision=config.train.precision)
    run_dir.write_record(record)
    evaluator = None
    started, cpu_started = time.perf_counter(), _cpu_seconds()
    try:
        context = policy_context_for(config, suite, dataset)
        seed_everything(seed)
        policy = build_policy(config, context)
        record.policy_provenance = policy.provenance()
        record.policy_source_hash = policy_source_hash(config.policy)
        run_dir.write_record(record)
        stats = compute_stats(dataset, policy.data_request.stats_keys, policy.data_request.pixel_sample_keys)
        policy.fit_normalizer(stats)
        in_memory = dataset.load_into_memory(IN_MEMORY_BYTES)
        sampler = WindowSampler(dataset, config.horizons, policy.obs_keys)
        probe, probe_epochs = None, ()
        if config.vision_probe is not None:
            probe, record.vision_dataset = vision_probe(suite, task, config, policy, run_dir, data_root, progress,
                                                        verify, device)
            probe_epochs = tuple(config.vision_probe.epochs(config.train.epochs))
            run_dir.write_record(record)
        evaluator = Evaluator(config, suite, task, context, seed, run_dir, device=str(device))
        record.layouts = layouts(suite, task, dataset, evaluator)
        final_epoch = config.train.epochs

        def evaluate(eval_policy, epoch: int) -> PendingEvaluation:
            videos = run_dir.videos if epoch == final_epoch else None
            return evaluator.submit(eval_policy, video_dir=videos)  # `eval.overlap`: training goes on meanwhile

        trainer = Trainer(policy, sampler, config.train, run_dir, seed, evaluate=evaluate, progress=progress,
                          logger=open_logger(logger, run_dir, str(run_dir.path), config.to_dict()),
                          config_hash=config_hash, device=device, probe=probe, probe_epochs=probe_epochs)
        state = trainer.fit()
        if trainer.resumed_at_epoch is not None:
            record.resumed_at_epochs.append(trainer.resumed_at_epoch)
        # CPU tensors: the weights load on any machine, with or without the device they trained on.
        final_state = {key: value.detach().cpu() for key, value in trainer.eval_policy().state_dict().items()}
        write_atomic(run_dir.weights, lambda tmp: torch.save(final_state, tmp))
        record.set_metrics(policy_metrics(state.eval_history, suite.config.top_k, config.eval.top_k))
        record.status, record.finished = "complete", now()
        record.parameters = sum(p.numel() for p in policy.parameters())
        record.vision = list(state.vision_history)
        evaluator.close()  # its workers, once reaped, count in this run's CPU time
        work = [*state.train_history, *(row.result for row in state.eval_history), *state.vision_history]
        record.timings = RunTimings(time.perf_counter() - started, state.step, trainer.data_wait_share(), in_memory,
                                    _cpu_seconds() - cpu_started, RunTimings.work_of([w.seconds for w in work]),
                                    RunTimings.work_of([w.cpu_seconds for w in work]), state.work_wall_seconds)
        record.weights = str(run_dir.weights)
        run_dir.write_record(record)
    except KeyboardInterrupt as exc:
        unrecorded = _record_stop(run_dir.mark_interrupted, record, exc)
        if unrecorded:
            print(f"warning: {run_dir.path} stopped{unrecorded}")
        raise
    except Exception as exc:
        unrecorded = _record_stop(run_dir.mark_failed, record, exc)
        if isinstance(exc, HarnessError) and not unrecorded:
            raise
        where = unrecorded or f"; traceback in {run_dir.record_path}"
        raise HarnessError(f"run {run_dir.path} failed ({exc.__class__.__name__}: {exc}){where}") from exc
    finally:
        if evaluator is not None:
            evaluator.close()
    trained = sum(e.epoch > 0 for e in record.evaluations)
    print(f"{task} {config.policy} seed {seed}: success {100 * record.success_top_k:.1f}% "
          f"({top_k_phrase(record.top_k, trained)}; untrained {100 * (record.success_untrained or 0):.0f}%) "
          f"-> {run_dir.path}")
    return record
