"""`harness analyze fit --run DIR`: how well a finished run's policy predicts its demonstrator's
actions, offline, on its training demos and on unseen layouts.

Vision reliance says a policy's actions depend on its images; it does not say the policy has learnt
its task. This analysis takes the final weights (eval mode: p-masking and crops off) and two sets of
windows chosen the way the vision probe chooses its own: the probe's held-out windows (demos of a
disjoint seed block, so unseen layouts) and as many windows of the training demos. On each it
measures the mean absolute error of the executed actions (the T_a actions from the last observed
step, those the evaluator executes, before the simulator clips them to its action space) against the
demonstrator's, for
- the policy (its full reverse process, the run's inference settings),
- the policy with every visual input taken from another window (one derangement, the same noise):
  whether what it reads from its images moves its actions the right way,
- always predicting the training windows' mean action.

A closed-loop 0% beside a training error far below the mean action's and a held-out error near it
says the policy fit its demos' layouts without generalising; one near the mean action's on both, that
it has not fit its demos; a policy that ignores its images errs the same with them shuffled. A run
trained without the probe has no held-out demos: its training columns alone are measured, on as many
windows as the probe's default. Written to the run's `offline_fit.json` (a record file: `harness
export` copies it, `harness report` tables it as `offline_fit_<suite>`); with an inference-only
`--option` (H3DP's `hierarchical_action=false`: f̂_K at every stage), to `offline_fit_<option>.json`
beside it, which export copies and the report does not table; a line is printed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import write_json_atomic
from harness.errors import HarnessError
from harness.runs import ActionFit


def executed(actions, horizons):
    """The T_a actions from the last observed step: those the evaluator executes."""
    first = horizons.obs_horizon - 1
    return actions[:, first:first + horizons.action_horizon]


def predicted(policy, batch: dict, batch_size: int, seed: int, device):
    """The policy's action chunks for every window, chunk i with torch seed `seed` + i (the same
    noise for the true and the shuffled observations)."""
    import torch

    from harness.evaluate.vision import in_chunks

    obs = {key: value for key, value in batch.items() if key != "action"}
    out = []
    with torch.no_grad():
        for index, chunk in enumerate(in_chunks(obs, batch_size, device)):
            torch.manual_seed(seed + index)
            out.append(policy.predict_action(chunk).cpu())
    return torch.cat(out)


def analyze_fit(run: Path, device: str | None = None, seed: int = 0,
                options: dict[str, dict[str, Any]] | None = None) -> ActionFit:
    """See the module docstring; `device` defaults to the one the run trained on (the reverse
    process's noise is drawn there: another device draws other noise). `options` ({policy: {key:
    value}}) change the policy built around the weights, for an inference-only change such as H3DP's
    `hierarchical_action`; the file's name then says which, as `harness eval`'s does."""
    from harness import provenance
    from harness.budgets import VisionProbeConfig
    from harness.devices import analysis_device
    from harness.evaluate.rerun import options_label
    from harness.evaluate.vision import HeldOutWindows, derangement
    from harness.policy_factory import policy_source_hash
    from harness.runs import finished_record, load_finished

    record = finished_record(run)  # a missing or unfinished run: refused before anything else
    if record.finished is None:
        raise HarnessError(f"{run}: its record names no finish time, which ties an offline fit to its weights")
    torch_device = analysis_device(run, record.device, device)
    finished = load_finished(run, torch_device, options)
    record, config, policy = finished.record, finished.config, finished.policy
    policy_options = (options or {}).get(record.config.policy, {})
    if record.policy_source_hash and policy_source_hash(config.policy) != record.policy_source_hash:
        raise HarnessError(f"{run}: the policy's code changed since this run trained; measure it from a checkout "
                           f"at its code {record.code_sha[:12]}")
    if finished.dataset.content_hash != record.dataset.content_hash:
        raise HarnessError(f"{finished.dataset.path} is not the training demo store this run used (hash "
                           f"{finished.dataset.content_hash[:12]}, the record's {record.dataset.content_hash[:12]})")
    has_held_out = config.vision_probe is not None and record.vision_dataset is not None
    probe = config.vision_probe if has_held_out else VisionProbeConfig()
    horizons = config.horizons
    stores = {"training": finished.dataset}
    if has_held_out:
        stores["held_out"] = finished.held_out_demos()
    windows = {name: HeldOutWindows.from_dataset(store, horizons, policy.obs_keys, probe).batch
               for name, store in stores.items()}
    training_actions = executed(windows["training"]["action"], horizons)
    mean_action = training_actions.reshape(-1, training_actions.shape[-1]).mean(0)

    def error(batch, actions=None) -> float:
        target = executed(batch["action"], horizons)
        if actions is None:
            actions = executed(predicted(policy, batch, probe.batch_size, seed, torch_device), horizons)
        return float((actions - target).abs().mean())

    held_out = shuffled = held_out_mean = None
    if has_held_out:
        batch = windows["held_out"]
        held_out, held_out_mean = error(batch), error(batch, mean_action)
        if policy.visual_keys:
            order = derangement(len(batch["action"]), np.random.default_rng(seed))
            shuffled = error({key: value[order] if key in policy.visual_keys else value
                              for key, value in batch.items()})
    result = ActionFit(
        record_finished=record.finished, dataset_hash=record.dataset.content_hash,
        vision_dataset_hash=record.vision_dataset.content_hash if has_held_out else None,
        windows=len(windows["training"]["action"]),
        held_out_windows=len(windows["held_out"]["action"]) if has_held_out else None, seed=seed,
        training_policy=error(windows["training"]), training_mean_action=error(windows["training"], mean_action),
        held_out_policy=held_out, held_out_shuffled=shuffled, held_out_mean_action=held_out_mean,
        code_sha=provenance.code_sha(), device=str(torch_device), policy_options=policy_options)
    errors = (result.training_policy, held_out, shuffled)
    if not all(np.isfinite(value) for value in errors if value is not None):
        raise HarnessError(f"{run}: the policy's actions are not finite (errors {errors}); its weights have "
                           "diverged, and nothing is written")
    out = finished.run_dir.offline_fit_in(options_label(policy_options) if policy_options else None)
    write_json_atomic(out, result.to_json())
    identity = record.identity

    def number(value: float | None) -> str:
        return "—" if value is None else f"{value:.3f}"

    options_text = "".join(f", {key}={value!r}" for key, value in sorted(policy_options.items()))
    print(f"{identity.task} {identity.policy} seed {identity.seed}{options_text}: executed-action error, training "
          f"({result.windows} windows) {result.training_policy:.3f} (mean action {result.training_mean_action:.3f}), "
          f"unseen layouts ({result.held_out_windows or 0} windows) {number(held_out)} "
          f"(mean action {number(held_out_mean)}), unseen with images shuffled {number(shuffled)}")
    print(f"wrote {out}")
    return result
