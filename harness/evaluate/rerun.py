"""`harness eval --run DIR`: evaluate a finished run's weights again (new episode count, videos,
asynchronous inference, temporal ensembling)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from harness.budgets import RunConfig
from harness.errors import HarnessError
from harness.executors import SYNC, Execution
from harness.results_store import write_json_atomic


@dataclasses.dataclass
class FinishedRun:
    path: Path
    record: dict[str, Any]
    config: RunConfig
    suite: Any
    context: Any
    policy: Any  # with the run's final (EMA) weights, in eval mode
    dataset: Any


def load_finished_run(run: Path) -> FinishedRun:
    import torch

    from harness import registry
    from harness.demo_store import DemoDataset
    from harness.policy_factory import build_policy, context_for_dataset

    record_path = run / "run.json"
    if not record_path.exists():
        raise HarnessError(f"{run} is not a run directory (no run.json)")
    record = json.loads(record_path.read_text())
    weights = run / "checkpoints" / "policy.pt"
    if record.get("status") != "complete" or not weights.exists():
        raise HarnessError(f"{run} has no finished weights (status {record.get('status')!r})")
    config = RunConfig.from_dict(record["config"], f"{record_path}: config")
    suite = registry.get("suites", config.suite)()
    dataset = DemoDataset(record["dataset"]["path"])
    context = context_for_dataset(config, dataset, suite)
    policy = build_policy(config, context)
    policy.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    return FinishedRun(run, record, config, suite, context, policy.eval(), dataset)


def evaluate_run(run: Path, episodes: int, workers: int | None, videos: bool,
                 execution: Execution = SYNC) -> dict:
    from harness.evaluator import Evaluator

    finished = load_finished_run(run)
    config = finished.config
    if workers is not None:
        config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, workers=workers))
    record = finished.record
    evaluator = Evaluator(config, record["task"], finished.context, record["seed"], run, execution)
    try:
        result = evaluator.evaluate(finished.policy, episodes, video_dir=run / "videos" if videos else None)
    finally:
        evaluator.close()
    suffix = "" if execution == SYNC else f"_{execution.label()}"
    out = run / f"eval_{episodes}{suffix}.json"
    write_json_atomic(out, {**result.to_dict(), "execution": dataclasses.asdict(execution)})
    rate = sum(e["steps_per_second"] for e in result.episodes) / len(result.episodes)
    print(f"{record['task']} {record['policy']} seed {record['seed']} ({execution.label()}): success "
          f"{100 * result.success_rate:.1f}% over {episodes} evaluation episodes, {rate:.1f} steps/s -> {out}")
    return result.to_dict()
