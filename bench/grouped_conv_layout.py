"""H3DP's train step and batch-1 inference with its layer encoders in NHWC (channels-last, the policy's
layout) vs NCHW, per budget, and the weight gradient of the first grouped convolution alone.

    python bench/grouped_conv_layout.py [--budgets quick,cpu] [--repeats 5]

On a CPU, oneDNN computes the weight gradient of a grouped convolution with few input channels per
group (H3DP's first layer: 4, the RGB-D channels of one depth layer) far slower in NCHW than in
NHWC. Both layouts run the same convolutions; this prints seconds and the NCHW/NHWC ratio measured
one after the other in this one run, and asserts nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from policy_latency import SUITE, synthetic_batch  # bench/ is this script's sys.path[0]
from timing import median_seconds, train_step_fn

from harness import provenance
from harness.budgets import resolve
from harness.policy_factory import build_policy, policy_context

LAYOUTS = {"NHWC": torch.channels_last, "NCHW": torch.contiguous_format}


def h3dp_latency(budget: str, memory_format: torch.memory_format, repeats: int) -> tuple[float, float]:
    config = resolve(budget, "metaworld", "h3dp")
    torch.manual_seed(0)
    policy = build_policy(config, policy_context(config, SUITE, 4, 4))
    policy.fit_normalizer({k: {"min": -np.ones(4), "max": np.ones(4)} for k in ("action", "proprio")})
    policy.encoder.memory_format = memory_format
    batch = synthetic_batch(config, config.train.batch_size)
    step = median_seconds(train_step_fn(policy, lambda: policy.compute_loss(batch)[0]), repeats)
    policy.eval()
    obs = {k: v[:1] for k, v in synthetic_batch(config, 1).items() if k != "action"}
    with torch.no_grad():
        infer = median_seconds(lambda: policy.predict_action(obs), repeats * 2)
    return step, infer


def first_conv_backward(budget: str, memory_format: torch.memory_format, repeats: int) -> float:
    """The first grouped conv of H3DP's encoders at the budget's batch, forward and weight gradient."""
    config = resolve(budget, "metaworld", "h3dp")
    policy = build_policy(config, policy_context(config, SUITE, 4, 4))
    conv = policy.encoder.net[0]
    side = policy.crop_size
    images = torch.rand(config.train.batch_size * config.horizons.obs_horizon, conv.in_channels, *side)
    images = images.contiguous(memory_format=memory_format)

    def step():
        conv.zero_grad()
        conv(images).sum().backward()

    return median_seconds(step, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--budgets", default="quick,cpu")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    # The gap depends on the CPU: oneDNN picks its kernels by instruction set (measured on an AVX2 AMD EPYC).
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {provenance.cpu()}, "
          f"AVX-512: {'avx512f' in Path('/proc/cpuinfo').read_text()}")
    print(f"{'budget':7s} {'what':28s} {'NHWC (s)':>9s} {'NCHW (s)':>9s} {'NCHW / NHWC':>12s}")
    for budget in args.budgets.split(","):
        conv = {name: first_conv_backward(budget, layout, args.repeats) for name, layout in LAYOUTS.items()}
        full = {name: h3dp_latency(budget, layout, args.repeats) for name, layout in LAYOUTS.items()}
        rows = [("first grouped conv, fwd+bwd", conv["NHWC"], conv["NCHW"]),
                ("H3DP train step", full["NHWC"][0], full["NCHW"][0]),
                ("H3DP inference (batch 1)", full["NHWC"][1], full["NCHW"][1])]
        for what, nhwc, nchw in rows:
            print(f"{budget:7s} {what:28s} {nhwc:9.3f} {nchw:9.3f} {nchw / nhwc:11.1f}x", flush=True)


if __name__ == "__main__":
    main()
