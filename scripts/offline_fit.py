"""How well a finished run's policy reproduces its own training demos, offline: the mean absolute
error of its predicted action chunks on random demo windows, per action dimension, beside that of
always predicting the demos' mean action. A closed-loop 0% with a ratio near 1 means the policy
has not fit its demos yet (too few steps or demos), not that evaluation is broken.

    python scripts/offline_fit.py RUNDIR [--windows 64] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from harness.data.sampler import WindowSampler
from harness.errors import run_reporting_errors
from harness.runs import load_finished


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="a finished run directory (run.json, checkpoints/policy.pt)")
    parser.add_argument("--windows", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    run = load_finished(args.run)
    sampler = WindowSampler(run.dataset, run.record.config.horizons, run.policy.obs_keys)
    chosen = np.random.default_rng(args.seed).choice(len(sampler), min(args.windows, len(sampler)), replace=False)
    windows = [sampler[int(i)] for i in chosen]
    batch = {key: torch.as_tensor(np.stack([w[key] for w in windows])) for key in windows[0]}
    actions = batch.pop("action")
    torch.manual_seed(args.seed)
    with torch.no_grad():
        predicted = run.policy.predict_action(batch)
    policy_error = (predicted - actions).abs().mean(dim=(0, 1))
    mean_error = (actions.reshape(-1, actions.shape[-1]).mean(0) - actions).abs().mean(dim=(0, 1))
    print(f"{len(windows)} demo windows of {args.run}")
    print("mean abs error per action dimension, policy:     ", np.round(policy_error.numpy(), 3))
    print("mean abs error per action dimension, mean action:", np.round(mean_error.numpy(), 3))
    print(f"policy / mean-action error: {float(policy_error.mean() / mean_error.mean()):.3f}")


if __name__ == "__main__":
    run_reporting_errors(main)
