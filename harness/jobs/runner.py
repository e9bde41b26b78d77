"""`harness run` and `harness train`: demos (cached) -> training -> evaluation -> results store.

One function per (suite, task, policy, seed, budget) run; a completed run with the same config
is skipped, an interrupted one resumes from its `latest` checkpoint, a failed one records its error.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from harness import provenance
from harness.budgets import RunConfig
from harness.collect import collect
from harness.demo_store import DemoDataset
from harness.errors import HarnessError
from harness.metrics import top_k_for_suite, top_k_success
from harness.results_store import RunDir, now, write_atomic
from harness.sampler import WindowSampler, WindowSpec, compute_stats
from harness.suites.base import Suite

# Datasets up to this size are decoded into RAM for training; larger ones are read lazily.
IN_MEMORY_BYTES = 4 * 1024**3


# Bumped when collection records new keys, so cached stores of an older layout are not reused.
DATASET_LAYOUT = "rgbd-pc"


def demo_path(data_root: Path, suite: Suite, task: str, config: RunConfig) -> Path:
    h, w = config.image_size
    name = f"{h}x{w}_n{config.demos}_seed{config.demo_seed}_{DATASET_LAYOUT}.zarr"
    return Path(data_root) / suite.name / task / name


def ensure_demos(suite: Suite, task: str, config: RunConfig, data_root: Path, progress: bool) -> DemoDataset:
    """The run's demonstrations: collected once per (task, size, count, seed) and reused."""
    path = demo_path(data_root, suite, task, config)
    if not path.exists():
        result = collect(suite, task, config.demos, config.demo_seed, path, image_size=tuple(config.image_size),
                         progress=progress)
        print(f"{task}: {result.summary_line()}")
    return DemoDataset(path)


def policy_metrics(eval_history: list[dict[str, Any]], suite: str) -> dict[str, Any]:
    trained = [row for row in eval_history if row["epoch"] > 0]
    k = top_k_for_suite(suite)
    rates = [row["success_rate"] for row in trained]
    untrained = [row["success_rate"] for row in eval_history if row["epoch"] == 0]
    return {"top_k": k, "success_top_k": top_k_success(rates, k) if rates else None,
            "success_final": rates[-1] if rates else None, "success_untrained": untrained[0] if untrained else None,
            "evaluations": [{"epoch": row["epoch"], "success_rate": row["success_rate"]} for row in eval_history]}


def run_one(suite: Suite, task: str, config: RunConfig, seed: int, out_root: Path, data_root: Path,
            progress: bool = True) -> dict[str, Any]:
    import torch

    from harness.evaluator import Evaluator
    from harness.policy_factory import build_policy, context_for_dataset
    from harness.trainer import Trainer, seed_everything

    suite.check_task(task)
    run_dir = RunDir(out_root, suite.name, task, config.policy, config.budget, seed)
    config_hash = config.hash()
    if run_dir.is_complete(config_hash):
        record = run_dir.record()
        print(f"skip {run_dir.path} (complete)")
        return record
    dataset = ensure_demos(suite, task, config, data_root, progress)
    record: dict[str, Any] = {
        "status": "running", "suite": suite.name, "task": task, "group": suite.group_of(task),
        "policy": config.policy, "budget": config.budget, "seed": seed, "config": config.to_dict(),
        "config_hash": config_hash, "simulator_versions": suite.versions(), **provenance.environment(),
        "suite_config": dataclasses.asdict(suite.config),
        "dataset": {"path": str(dataset.path), "content_hash": dataset.content_hash, "episodes": dataset.n_episodes,
                    "frames": dataset.n_frames, "expert_success_rate": dataset.attrs.get("expert_success_rate")},
        "started": (run_dir.record() or {}).get("started", now()),
    }
    run_dir.write_record(record)
    evaluator = None
    started = time.perf_counter()
    try:
        spec = WindowSpec(config.horizons["obs"], config.horizons["action"], config.horizons["pred"])
        context = context_for_dataset(config, dataset, suite)
        seed_everything(seed)
        policy = build_policy(config, context)
        record["policy_provenance"] = policy.provenance()
        run_dir.write_record(record)
        stats = compute_stats(dataset, tuple(k for k in policy.normalized_keys if k in dataset.arrays))
        policy.fit_normalizer(stats)
        in_memory = dataset.load_into_memory(IN_MEMORY_BYTES)
        sampler = WindowSampler(dataset, spec, policy.obs_keys)
        evaluator = Evaluator(config, task, context, seed, run_dir.path)
        final_epoch = config.train.epochs

        def evaluate(eval_policy, epoch: int) -> dict[str, Any]:
            videos = run_dir.videos if epoch == final_epoch else None
            return evaluator.evaluate(eval_policy, video_dir=videos).to_dict()

        trainer = Trainer(policy, sampler, config.train, run_dir, seed, evaluate=evaluate, progress=progress)
        state = trainer.fit()
        weights = run_dir.path / "checkpoints" / "policy.pt"
        final_state = trainer.eval_policy().state_dict()
        write_atomic(weights, lambda tmp: torch.save(final_state, tmp))
        record.update({
            "status": "complete", "finished": now(), **policy_metrics(state.eval_history, suite.config.simulator),
            "parameters": sum(p.numel() for p in policy.parameters()),
            "timings": {"seconds_this_session": time.perf_counter() - started, "steps": state.step,
                        "data_wait_share": trainer.data_wait_share(), "dataset_in_memory": in_memory},
            "weights": str(weights),
        })
        run_dir.write_record(record)
    except KeyboardInterrupt as exc:
        run_dir.mark_failed(record, exc)
        raise
    except Exception as exc:
        run_dir.mark_failed(record, exc)
        if isinstance(exc, HarnessError):
            raise
        raise HarnessError(f"run {run_dir.path} failed ({exc.__class__.__name__}: {exc}); "
                           f"traceback in {run_dir.record_path}") from exc
    finally:
        if evaluator is not None:
            evaluator.close()
    top = record["success_top_k"]
    print(f"{task} {config.policy} seed {seed}: top-{record['top_k']} success {100 * top:.1f}% "
          f"(untrained {100 * (record['success_untrained'] or 0):.0f}%) -> {run_dir.path}")
    return record
