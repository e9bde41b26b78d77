"""How well finished runs' policies predict the demonstrators' actions, offline: on unseen layouts
(the run's own vision-probe windows, held-out demos of a disjoint seed block) and on as many windows
of its training demos, chosen the same way.

Per run, the mean absolute error of the executed actions (the T_a actions from the last observed
step, those the evaluator executes, before the simulator clips them to its action space) against the
demonstrator's, for
- the policy (its full reverse process, inference settings of the run),
- the policy with every visual input taken from another window (one derangement; same noise), so
  an offline sign of whether what it reads from its images moves its actions the right way,
- always predicting the training windows' mean action.

A closed-loop 0% beside a training error far below the mean action's and a held-out error near it
says the policy has fit its demos' layouts without generalising to new ones; one near the mean
action's on both, that it has not fit its demos; a policy that ignores its images errs the same with
them shuffled. A run trained without the vision probe (records before it) has no held-out demos: its
training columns alone are measured, on as many windows as the probe's default.

    python scripts/offline_fit.py RUNDIR [RUNDIR ...] [--out FILE.md] [--seed 0] [--device cpu]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.errors import HarnessError, run_reporting_errors


@dataclass(frozen=True)
class ActionFit:
    """One run's executed-action errors (mean absolute, environment units); held-out columns None
    where the run has no held-out demos."""

    run: str
    windows: int
    top_k: int
    success_top_k: float | None
    training_policy: float
    training_mean_action: float
    held_out_policy: float | None
    held_out_shuffled: float | None  # None also where the policy has no visual input
    held_out_mean_action: float | None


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


def fit_of(run_path: Path, seed: int, device: str = "cpu") -> ActionFit:
    from harness.budgets import VisionProbeConfig
    from harness.evaluate.vision import HeldOutWindows, derangement
    from harness.policy_factory import policy_source_hash
    from harness.runs import load_finished

    run = load_finished(run_path, device)  # refuses a missing or unfinished run
    record, config, policy = run.record, run.config, run.policy
    if record.policy_source_hash and policy_source_hash(config.policy) != record.policy_source_hash:
        raise HarnessError(f"{run_path}: the policy's code changed since this run trained; measure it from a "
                           f"checkout at its code {record.code_sha[:12]}")
    has_held_out = config.vision_probe is not None and record.vision_dataset is not None
    probe = config.vision_probe if has_held_out else VisionProbeConfig()
    horizons = config.horizons
    if run.dataset.content_hash != record.dataset.content_hash:
        raise HarnessError(f"{run.dataset.path} is not the training demo store this run used (hash "
                           f"{run.dataset.content_hash[:12]}, the record's {record.dataset.content_hash[:12]})")
    stores = {"training": run.dataset}
    if has_held_out:
        stores["held_out"] = run.held_out_demos()
    windows = {name: HeldOutWindows.from_dataset(store, horizons, policy.obs_keys, probe).batch
               for name, store in stores.items()}
    training_actions = executed(windows["training"]["action"], horizons)
    mean_action = training_actions.reshape(-1, training_actions.shape[-1]).mean(0)

    def error(batch, actions=None) -> float:
        target = executed(batch["action"], horizons)
        if actions is None:
            actions = executed(predicted(policy, batch, probe.batch_size, seed, device), horizons)
        return float((actions - target).abs().mean())

    held_out = shuffled = held_out_mean = None
    if has_held_out:
        batch = windows["held_out"]
        held_out, held_out_mean = error(batch), error(batch, mean_action)
        if policy.visual_keys:
            order = derangement(len(batch["action"]), np.random.default_rng(seed))
            shuffled = error({key: value[order] if key in policy.visual_keys else value
                              for key, value in batch.items()})
    identity = record.identity
    return ActionFit(
        run=f"{identity.task} {identity.policy} seed {identity.seed}", windows=len(windows["training"]["action"]),
        top_k=record.top_k, success_top_k=record.success_top_k,
        training_policy=error(windows["training"]), training_mean_action=error(windows["training"], mean_action),
        held_out_policy=held_out, held_out_shuffled=shuffled, held_out_mean_action=held_out_mean)


def table(fits: list[ActionFit]) -> str:
    import pandas as pd

    from harness.report.markdown import to_markdown

    def number(value: float | None) -> str:
        return "—" if value is None else f"{value:.3f}"

    rows = [{"run": f.run,
             "top-k %": "—" if f.success_top_k is None else f"{100 * f.success_top_k:.1f} (k={f.top_k})",
             "training: policy / mean action": f"{f.training_policy:.3f} / {f.training_mean_action:.3f}",
             "unseen layouts: policy / mean action": f"{number(f.held_out_policy)} / {number(f.held_out_mean_action)}",
             "unseen, images shuffled": number(f.held_out_shuffled),
             "unseen ÷ training (policy)": "—" if f.held_out_policy is None
             else f"{f.held_out_policy / f.training_policy:.2f}"} for f in fits]
    return to_markdown(pd.DataFrame(rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories (run.json, checkpoints/policy.pt)")
    parser.add_argument("--out", type=Path, help="write the table, with the command, to this Markdown file")
    parser.add_argument("--seed", type=int, default=0, help="the reverse process's noise and the derangement")
    parser.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N (the noise drawn differs by device)")
    args = parser.parse_args()
    if args.out is not None and args.out.exists():
        raise HarnessError(f"{args.out} exists; nothing written (choose another --out or remove it)")
    from harness.devices import resolve_device

    device = str(resolve_device(args.device))  # an unavailable device: one error before any run loads
    fits = [fit_of(run, args.seed, device) for run in args.runs]
    text = table(fits)
    print(text)
    if args.out is not None:
        import torch

        from harness import provenance
        from harness.atomic import write_text_atomic

        windows = sorted({f.windows for f in fits})
        write_text_atomic(args.out, (
            "Executed actions' mean absolute error (environment units) against the demonstrator's, final "
            f"weights, {'/'.join(map(str, windows))} windows of each run's held-out demos (unseen layouts) and "
            "as many of its training demos; images shuffled: every visual input from another window "
            f"(one derangement, same noise). Measured at {provenance.code_sha()} with torch {torch.__version__} "
            f"on {device} (each run's own code is in its record).\n\n"
            f"`python scripts/offline_fit.py {' '.join(map(str, args.runs))} --seed {args.seed} --device {args.device} "
            f"--out {args.out}`"
            f"\n\n{text}\n"))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    run_reporting_errors(main)
