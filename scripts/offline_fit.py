"""How well finished runs' policies predict the demonstrators' actions, offline: on unseen layouts
(the run's own vision-probe windows, held-out demos of a disjoint seed block) and on as many windows
of its training demos, chosen the same way.

Per run, the mean absolute error of the executed actions (the T_a actions from the last observed
step, what the environment would receive) against the demonstrator's, for
- the policy (its full reverse process, inference settings of the run),
- the policy with every visual input taken from another window (one derangement; same noise), so
  an offline sign of whether what it reads from its images moves its actions the right way,
- always predicting the training windows' mean action.

A closed-loop 0% beside a training error far below the mean action's and a held-out error near it
says the policy has fit its demos' layouts without generalising to new ones; a policy that ignores
its images errs the same with them shuffled.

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
    """One run's executed-action errors (mean absolute, environment units)."""

    run: str
    windows: int
    success_top_k: float
    held_out_policy: float
    held_out_shuffled: float | None  # None: the policy has no visual input
    held_out_mean_action: float
    training_policy: float
    training_mean_action: float


def executed(actions, horizons):
    """The T_a actions from the last observed step: those the environment receives."""
    first = horizons.obs_horizon - 1
    return actions[:, first:first + horizons.action_horizon]


def predicted(policy, batch: dict, batch_size: int, seed: int, device):
    """The policy's action chunks for every window, chunk i with torch seed `seed` + i (the same
    noise for the true and the shuffled observations)."""
    import torch

    obs = {key: value for key, value in batch.items() if key != "action"}
    out = []
    with torch.no_grad():
        for index, first in enumerate(range(0, len(batch["action"]), batch_size)):
            torch.manual_seed(seed + index)
            chunk = {key: value[first:first + batch_size].to(device) for key, value in obs.items()}
            out.append(policy.predict_action(chunk).cpu())
    return torch.cat(out)


def fit_of(run_path: Path, seed: int, device: str = "cpu") -> ActionFit:
    from harness.data.demo_store import DemoDataset
    from harness.evaluate.vision import HeldOutWindows, derangement
    from harness.runs import dataset_location, load_finished

    run = load_finished(run_path, device)  # refuses a missing or unfinished run
    record, config, policy = run.record, run.config, run.policy
    probe = config.vision_probe
    if probe is None or record.vision_dataset is None:
        raise HarnessError(f"{run_path}: its training probed no held-out demos, so there are no unseen layouts to fit")
    held_out = DemoDataset(dataset_location(run.run_dir, record.vision_dataset))
    horizons = config.horizons
    windows = {name: HeldOutWindows.from_dataset(store, horizons, policy.obs_keys, probe).batch
               for name, store in (("held_out", held_out), ("training", run.dataset))}
    training_actions = executed(windows["training"]["action"], horizons)
    mean_action = training_actions.reshape(-1, training_actions.shape[-1]).mean(0)

    def error(batch, actions=None) -> float:
        target = executed(batch["action"], horizons)
        if actions is None:
            actions = executed(predicted(policy, batch, probe.batch_size, seed, device), horizons)
        return float((actions - target).abs().mean())

    shuffled = None
    if policy.visual_keys:
        batch = windows["held_out"]
        order = derangement(len(batch["action"]), np.random.default_rng(seed))
        deranged = {key: value[order] if key in policy.visual_keys else value for key, value in batch.items()}
        shuffled = error(deranged)
    return ActionFit(
        run=f"{record.identity.task} {record.identity.policy} seed {record.identity.seed}",
        windows=len(windows["held_out"]["action"]),
        success_top_k=record.success_top_k,
        held_out_policy=error(windows["held_out"]), held_out_shuffled=shuffled,
        held_out_mean_action=error(windows["held_out"], mean_action),
        training_policy=error(windows["training"]), training_mean_action=error(windows["training"], mean_action))


def table(fits: list[ActionFit]) -> str:
    import pandas as pd

    from harness.report.markdown import to_markdown

    rows = [{"run": f.run, "top-5 %": f"{100 * f.success_top_k:.1f}",
             "training: policy / mean action": f"{f.training_policy:.3f} / {f.training_mean_action:.3f}",
             "unseen layouts: policy / mean action": f"{f.held_out_policy:.3f} / {f.held_out_mean_action:.3f}",
             "unseen, images shuffled": "—" if f.held_out_shuffled is None else f"{f.held_out_shuffled:.3f}",
             "unseen ÷ training (policy)": f"{f.held_out_policy / f.training_policy:.2f}"} for f in fits]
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
