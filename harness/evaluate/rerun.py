"""`harness eval --run DIR`: evaluate a finished run's weights again (new episode count, videos,
asynchronous inference, temporal ensembling, another lockstep batch)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.atomic import write_json_atomic
from harness.evaluate.executors import SYNC, Execution
from harness.runs import EvalResult, load_finished


@dataclass(frozen=True)
class Reevaluation:
    """What `harness eval` writes (eval_<N>[_<mode>].json): the evaluation, with the settings it ran under."""

    result: EvalResult
    execution: Execution
    eval_batch: int
    device: str

    def to_json(self) -> dict[str, Any]:
        return {**self.result.to_json(), "execution": dataclasses.asdict(self.execution),
                "eval_batch": self.eval_batch, "device": self.device}


def evaluate_run(run: Path, episodes: int, workers: int | None, videos: bool,
                 execution: Execution = SYNC, device: str = "auto", batch: int | None = None) -> EvalResult:
    from harness.devices import resolve_device
    from harness.evaluate.evaluator import Evaluator

    torch_device = resolve_device(device)
    finished = load_finished(run, torch_device)
    record, run_dir = finished.record, finished.run_dir
    config = record.config
    overrides = {key: value for key, value in (("workers", workers), ("batch", batch)) if value is not None}
    config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, **overrides))
    identity = record.identity
    evaluator = Evaluator(config, finished.suite, identity.task, finished.context, identity.seed, run_dir, execution,
                          device=str(torch_device))
    try:
        result = evaluator.evaluate(finished.policy, episodes, video_dir=run_dir.videos if videos else None)
    finally:
        evaluator.close()
    # A lockstep grouping other than the run's own is part of the file's name: its outcomes may differ.
    label = "_".join(([] if execution == SYNC else [execution.label()])
                     + ([f"batch{batch}"] if batch is not None and batch != record.config.eval.batch else []))
    out = run_dir.reevaluation(episodes, label or None)
    write_json_atomic(out, Reevaluation(result, execution, config.eval.batch, str(torch_device)).to_json())
    rate = sum(e.steps_per_second for e in result.episodes) / len(result.episodes)
    print(f"{identity.task} {identity.policy} seed {identity.seed} ({execution.label()}): success "
          f"{100 * result.success_rate:.1f}% over {episodes} evaluation episodes, {rate:.1f} steps/s -> {out}")
    return result
