"""Does an H3DP run's coarse-to-fine inference condition on features it was trained on? On the run's
held-out vision-probe windows, the denoising error of each stage's timesteps conditioned on the
finest f̂_K (what Eq. 5 trains on) and on the stage's own f̂_k (what the reverse process gives it),
with the same noise and timesteps. A ratio well above 1 means the stage acts on an unfamiliar
condition (results/README.md, "Vision reliance").

    python scripts/stage_condition_error.py RUNDIR
"""

from __future__ import annotations

import argparse

import torch

from harness.errors import HarnessError, run_reporting_errors
from harness.evaluate.vision import HeldOutWindows, denoising_errors
from harness.runs import load_finished


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="a finished H3DP run directory (run.json, checkpoints/policy.pt)")
    args = parser.parse_args()
    run = load_finished(args.run)
    record, policy = run.record, run.policy
    if record.vision_dataset is None or record.config.vision_probe is None:
        raise HarnessError(f"{args.run} has no vision probe (its budget sets none)")
    if policy.denoising_stage(torch.zeros(1, dtype=torch.long)) is None:
        raise HarnessError(f"{args.run}: its policy has one condition for every denoising step")
    if getattr(policy.config, "train_condition", "final") != "final":
        raise HarnessError(f"{args.run}: it trained each stage on its own f̂_k (train_condition: stage), so its "
                           "training loss is already the staged one and the ratio is 1 by construction")
    held_out = run.held_out_demos()  # refused where it is not the store the run was probed on
    windows = HeldOutWindows.from_dataset(held_out, record.config.horizons, policy.obs_keys, record.config.vision_probe)
    batch_size = record.config.vision_probe.batch_size
    with torch.no_grad():
        final, steps = denoising_errors(policy.compute_loss, windows.batch, batch_size)
        own, _ = denoising_errors(policy.staged_loss, windows.batch, batch_size)
    stage = policy.denoising_stage(steps)
    for k in range(int(stage.max()) + 1):
        chosen = stage == k
        trained, used = float(final[chosen].mean()), float(own[chosen].mean())
        print(f"stage {k + 1}: error with f̂_K {trained:.4f}, with its own f̂_{k + 1} {used:.4f}, "
              f"ratio {used / trained:.2f}")


if __name__ == "__main__":
    run_reporting_errors(main)
