"""`harness eval --run DIR`: evaluate a finished run's weights again (new episode count, videos)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from harness.budgets import RunConfig
from harness.errors import HarnessError
from harness.results_store import write_json_atomic


def evaluate_run(run: Path, episodes: int, workers: int | None, videos: bool) -> dict:
    import torch

    from harness import registry
    from harness.demo_store import DemoDataset
    from harness.evaluator import Evaluator
    from harness.policy_factory import build_policy, context_for_dataset

    record_path = run / "run.json"
    if not record_path.exists():
        raise HarnessError(f"{run} is not a run directory (no run.json)")
    record = json.loads(record_path.read_text())
    weights = run / "checkpoints" / "policy.pt"
    if record.get("status") != "complete" or not weights.exists():
        raise HarnessError(f"{run} has no finished weights (status {record.get('status')!r})")
    config = RunConfig.from_dict(record["config"], f"{record_path}: config")
    if workers is not None:
        config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, workers=workers))
    suite = registry.get("suites", config.suite)()
    context = context_for_dataset(config, DemoDataset(record["dataset"]["path"]), suite)
    policy = build_policy(config, context)
    policy.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    evaluator = Evaluator(config, record["task"], context, record["seed"], run)
    try:
        result = evaluator.evaluate(policy, episodes, video_dir=run / "videos" if videos else None)
    finally:
        evaluator.close()
    out = run / f"eval_{episodes}.json"
    write_json_atomic(out, result.to_dict())
    print(f"{record['task']} {record['policy']} seed {record['seed']}: success {100 * result.success_rate:.1f}% "
          f"over {episodes} evaluation episodes -> {out}")
    return result.to_dict()
