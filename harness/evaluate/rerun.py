"""`harness eval --run DIR`: evaluate a finished run's weights again (new episode count, videos,
asynchronous inference, temporal ensembling, another lockstep batch, an inference-only policy option)."""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.atomic import write_json_atomic
from harness.errors import HarnessError
from harness.evaluate.executors import SYNC, Execution
from harness.runs import EvalResult, load_finished

MAX_FILE_NAME = 255  # bytes, as ext4 and most filesystems allow


@dataclass(frozen=True)
class Reevaluation:
    """What `harness eval` writes (eval_<N>[_<mode>].json): the evaluation, with the settings it ran under."""

    result: EvalResult
    execution: Execution
    eval_batch: int
    device: str
    policy_options: dict[str, Any] = field(default_factory=dict)  # `--option`s over the run's own

    def to_json(self) -> dict[str, Any]:
        return {**self.result.to_json(), "execution": dataclasses.asdict(self.execution),
                "eval_batch": self.eval_batch, "device": self.device, "policy_options": self.policy_options}


def options_label(options: dict[str, Any]) -> str:
    """`--option`s as part of a file name: hierarchical_action=false -> hierarchical_action-false, two
    joined by +, as the execution modes are."""
    parts = []
    for key, value in sorted(options.items()):
        text = value if isinstance(value, str) else json.dumps(value)
        parts.append(re.sub(r"[^A-Za-z0-9._-]+", "-", f"{key}-{text}").strip("-"))
    return "+".join(parts)


def evaluate_run(run: Path, episodes: int, workers: int | None, videos: bool,
                 execution: Execution = SYNC, device: str = "auto", batch: int | None = None,
                 options: dict[str, dict[str, Any]] | None = None) -> EvalResult:
    from harness.devices import resolve_device
    from harness.evaluate.evaluator import Evaluator

    torch_device = resolve_device(device)
    finished = load_finished(run, torch_device, options)
    record, run_dir = finished.record, finished.run_dir
    policy_options = (options or {}).get(record.config.policy, {})
    # The workers rebuild the policy from this config: the one the options went into.
    config = finished.config
    overrides = {key: value for key, value in (("workers", workers), ("batch", batch)) if value is not None}
    config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, **overrides))
    identity = record.identity
    # A lockstep grouping other than the run's own is part of the file's name: its outcomes may differ.
    # So is a policy option. Named before any episode, so a name no folder takes fails first.
    label = "_".join(([] if execution == SYNC else [execution.label()])
                     + ([f"batch{batch}"] if batch is not None and batch != record.config.eval.batch else [])
                     + ([options_label(policy_options)] if policy_options else []))
    out = run_dir.reevaluation(episodes, label or None)
    if len(out.name.encode()) > MAX_FILE_NAME:
        raise HarnessError(f"the re-evaluation's file name would be {len(out.name.encode())} bytes long (at most "
                           f"{MAX_FILE_NAME}): shorten the --option values")
    evaluator = Evaluator(config, finished.suite, identity.task, finished.context, identity.seed, run_dir, execution,
                          device=str(torch_device))
    try:
        result = evaluator.evaluate(finished.policy, episodes, video_dir=run_dir.videos if videos else None)
    finally:
        evaluator.close()
    write_json_atomic(out, Reevaluation(result, execution, config.eval.batch, str(torch_device),
                                        policy_options).to_json())
    rate = sum(e.steps_per_second for e in result.episodes) / len(result.episodes)
    options_text = "".join(f", {key}={json.dumps(value)}" for key, value in sorted(policy_options.items()))
    print(f"{identity.task} {identity.policy} seed {identity.seed} ({execution.label()}{options_text}): success "
          f"{100 * result.success_rate:.1f}% over {episodes} evaluation episodes, {rate:.1f} steps/s -> {out}")
    return result
