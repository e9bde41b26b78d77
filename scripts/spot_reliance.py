"""Can a policy learn to read its images at all? Train it on the spot task of the vision-reliance
tests (frames whose one bright square sits where the action says, no proprioception: the action can
be read off the image and off nothing else) and print its vision reliance every few steps. A policy
whose visual pathway cannot learn stays at ~0 however long it trains; DP reads +2.5 by 500 steps.
About 40 s for 500 steps of H3DP on one core. This is how H3DP's consistency-loss weight was chosen
(results/README.md, "Vision reliance").

    python scripts/spot_reliance.py h3dp [--steps 500] [--every 100] [--option h3dp.alpha=1.0 ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

from harness.budgets import parse_options, resolve
from harness.errors import HarnessError, run_reporting_errors
from harness.evaluate.vision import HeldOutWindows, measure

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the spot task is the tests' own
from tests.test_vision_reliance import PROBE, policy_and_windows, write_spot_store  # noqa: E402

LEARNING_RATE = 1e-3  # the spot test's


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy", help="an image policy (dp, dp_depth, h3dp, ...)")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--every", type=int, default=100, help="probe every this many steps")
    parser.add_argument("--option", action="append", metavar="POLICY.KEY=VALUE", help="a policy option (repeatable)")
    args = parser.parse_args()
    if args.steps < 0 or args.every < 1:
        raise HarnessError(f"--steps must be at least 0 and --every at least 1, got {args.steps} and {args.every}")
    given = parse_options(args.option)
    if set(given) - {args.policy}:
        raise HarnessError(f"--option names {', '.join(sorted(set(given) - {args.policy}))}, not {args.policy}")
    options = given.get(args.policy, {})
    with tempfile.TemporaryDirectory() as tmp:
        policy, _ = policy_and_windows(Path(tmp), args.policy, use_proprio=False, **options)
        windows = HeldOutWindows.from_dataset(write_spot_store(Path(tmp) / "spots.zarr"),
                                              resolve("smoke", "metaworld", args.policy).horizons, policy.obs_keys,
                                              PROBE)
        optimizer = torch.optim.AdamW(policy.parameters(), lr=LEARNING_RATE)
        started = time.perf_counter()
        for step in range(args.steps + 1):
            if step % args.every == 0 or step == args.steps:
                probe = measure(policy, windows, PROBE, epoch=0, step=step)
                print(f"{args.policy} {options or ''} step {step}: loss {probe.loss_true:.4f}, reliance "
                      f"{probe.reliance:+.3f} ± {probe.reliance_std:.3f}, condition's relative spread "
                      f"{probe.feature_relative_std:.4f}"
                      + (f", by stage {' '.join(f'{r:+.2f}' for r in probe.reliance_by_stage)}"
                         if probe.reliance_by_stage else "")
                      + f" ({time.perf_counter() - started:.0f} s)", flush=True)
            if step == args.steps:
                break
            policy.train()
            loss, _ = policy.compute_loss(windows.batch)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()


if __name__ == "__main__":
    run_reporting_errors(main)
