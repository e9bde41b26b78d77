"""Peak resident memory while training on a demo store, read lazily or decoded into RAM.

    python bench/train_memory.py --data DATASET.zarr [--policy dp] [--steps 30] [--lazy]

Run once with and once without --lazy (each in its own process: peak RSS only grows). Prints the
dataset's decoded size and the process's peak RSS.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource

import torch

from harness.budgets import resolve
from harness.data.demo_store import DemoDataset
from harness.data.sampler import WindowSampler, compute_stats
from harness.policy_factory import build_policy, policy_context
from harness.suites.base import SuiteConfig
from harness.train.trainer import WindowDataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--policy", default="dp")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--lazy", action="store_true", help="read windows from disk (no in-RAM copy)")
    args = parser.parse_args()
    dataset = DemoDataset(args.data)
    config = resolve("cpu", "metaworld", args.policy)
    config = dataclasses.replace(config, image_size=tuple(dataset.arrays["rgb"].shape[1:3]))
    policy = build_policy(config, policy_context(config, SuiteConfig.packaged("metaworld"), 4, 4))
    policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
    if not args.lazy:
        dataset.load_into_memory(1 << 40)
    loader = torch.utils.data.DataLoader(WindowDataset(WindowSampler(dataset, config.horizons, policy.obs_keys)),
                                         batch_size=config.train.batch_size, shuffle=True)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4)
    steps = 0
    for batch in loader:
        if steps == args.steps:
            break
        steps += 1
        loss, _ = policy.compute_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    decoded_mib = dataset.stored_bytes() / 2**20
    mode = "lazy" if args.lazy else "in RAM"
    print(f"{dataset.n_episodes} demos, {dataset.n_frames} frames at {config.image_size}: decoded "
          f"{decoded_mib:.0f} MiB; {mode}: peak RSS {peak_mib:.0f} MiB after {steps} steps (loss {float(loss):.3f})")


if __name__ == "__main__":
    main()
