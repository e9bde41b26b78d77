"""Train-step and inference latency of policies per budget, and the trainer's data-loading share.

    python bench/policy_latency.py [--budgets smoke,cpu,paper] [--policies dp,dp_depth,h3dp,dp3] [--data DATASET.zarr]
    python bench/policy_latency.py --policies dp,h3dp,carp,dp_dinov2 --option dp_dinov2.weights=random

Latency does not depend on weights, so DP-DINOv2 may be timed at random initialisation (say so with
--option). CARP's train step is that of its second (transformer) phase.

Ratios are against the first policy of the list (dp) in the same budget: the same U-Net and
diffusion settings, so H3DP/DP inference isolates the cost of its visual hierarchy.

Prints numbers (seconds and ratios measured in this one run), never asserts on them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from timing import median_seconds, train_step_fn  # bench/ is this script's sys.path[0]

from harness.budgets import resolve, with_options
from harness.devices import autocast
from harness.errors import run_reporting_errors
from harness.jobs.plan import check_options
from harness.policy_factory import build_policy, policy_context
from harness.suites.base import SuiteConfig

# The suite whose depth range the policies are built for and the synthetic depth is drawn from.
SUITE = SuiteConfig.packaged("metaworld")


def synthetic_batch(config, batch_size: int) -> dict[str, torch.Tensor]:
    h, w = config.image_size
    t_o, t_p = config.horizons.obs_horizon, config.horizons.pred_horizon
    d_min, d_max = SUITE.depth_range_m
    points = torch.rand(batch_size, t_o, 512, 3)
    return {"rgb": torch.randint(0, 255, (batch_size, t_o, h, w, 3), dtype=torch.uint8),
            "depth": d_min + (d_max - d_min) * torch.rand(batch_size, t_o, h, w),
            "proprio": torch.randn(batch_size, t_o, 4),
            "point_cloud_ideal": points, "point_cloud_no_ideal": points,
            "action": torch.rand(batch_size, t_p, 4) * 2 - 1}


def model_latency(budget: str, policy_name: str, repeats: int, train: bool = True,
                  options: dict | None = None, precision: str = "fp32") -> tuple[float, float, int]:
    config = with_options(resolve(budget, "metaworld", policy_name), options or {})
    policy = build_policy(config, policy_context(config, SUITE, 4, 4))
    policy.fit_normalizer({k: {"min": -np.ones(4), "max": np.ones(4)} for k in ("action", "proprio")})
    if policy.training_phases:
        policy.set_phase(policy.training_phases[-1])
    batch = synthetic_batch(config, config.train.batch_size)
    train_step = train_step_fn(policy, lambda: policy.compute_loss(batch)[0],
                               lambda: autocast(torch.device("cpu"), precision))
    step = median_seconds(train_step, repeats) if train else float("nan")
    policy.eval()
    obs = {k: v[:1] for k, v in synthetic_batch(config, 1).items() if k != "action"}
    infer = median_seconds(lambda: policy.predict_action(obs), repeats * 2)
    return step, infer, sum(p.numel() for p in policy.parameters())


def data_wait_share(dataset_path: str, policy_name: str, steps: int) -> tuple[float, float]:
    """Share of trainer step time spent waiting for batches, lazily from disk and from RAM."""
    from harness.data.demo_store import DemoDataset
    from harness.data.sampler import WindowSampler
    from harness.train.trainer import WindowDataset

    config = resolve("cpu", "metaworld", policy_name)
    shares = []
    for in_memory in (False, True):
        dataset = DemoDataset(dataset_path)
        if in_memory:
            dataset.load_into_memory(1 << 40)
        if tuple(dataset.arrays["rgb"].shape[1:3]) != tuple(config.image_size):
            raise SystemExit(f"--data must hold {config.image_size} images (the cpu budget's)")
        policy = build_policy(config, policy_context(config, SUITE, 4, 4))
        policy.fit_normalizer({k: {"min": -np.ones(4), "max": np.ones(4)} for k in ("action", "proprio")})
        train_step = train_step_fn(policy, lambda batch, policy=policy: policy.compute_loss(batch)[0])
        loader = torch.utils.data.DataLoader(WindowDataset(WindowSampler(dataset, config.horizons,
                                                                         policy.obs_keys)),
                                             batch_size=config.train.batch_size, shuffle=True)
        waited = computed = 0.0
        iterator = iter(loader)
        for _ in range(steps):
            t0 = time.perf_counter()
            batch = next(iterator)
            t1 = time.perf_counter()
            train_step(batch)
            waited, computed = waited + t1 - t0, computed + time.perf_counter() - t1
        shares.append(waited / (waited + computed))
    return shares[0], shares[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--budgets", default="smoke,cpu,paper")
    parser.add_argument("--policies", default="dp,dp_depth,h3dp,dp3")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--data", help="an 84x84 demo store, to measure the data-loading share")
    parser.add_argument("--inference-only", action="store_true", help="skip train steps (paper-size models)")
    parser.add_argument("--option", action="append", metavar="POLICY.KEY=VALUE", help="as in `harness run`")
    parser.add_argument("--precisions", default="fp32",
                        help="comma list of autocast precisions for the train step, e.g. fp32,bf16 (measured "
                             "one after the other per policy, so their ratio compares)")
    args = parser.parse_args()
    options = check_options(args.option, args.policies.split(","))  # an option of no policy measured: an error
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    precisions = args.precisions.split(",")
    print(f"{'budget':7s} {'policy':10s} {'precision':9s} {'params':>9s} {'train step (s)':>15s} "
          f"{'inference (s)':>14s} {'vs dp (train, infer)':>22s} {'train vs fp32':>14s}")
    for budget in args.budgets.split(","):
        reference = None
        for policy_name in args.policies.split(","):
            fp32_step = None
            for precision in precisions:
                step, infer, params = model_latency(budget, policy_name, args.repeats, train=not args.inference_only,
                                                    options=options, precision=precision)
                reference = reference or (step, infer)
                fp32_step = step if precision == "fp32" else fp32_step
                versus = f"{step / fp32_step:13.2f}x" if fp32_step else f"{'':14s}"
                print(f"{budget:7s} {policy_name:10s} {precision:9s} {params / 1e6:8.2f}M {step:15.3f} {infer:14.4f} "
                      f"{step / reference[0]:10.2f}x {infer / reference[1]:9.2f}x {versus}", flush=True)
    if args.data:
        lazy, ram = data_wait_share(args.data, args.policies.split(",")[0], steps=30)
        print(f"data-loading share of step time (cpu budget, batch 64): lazy zarr reads {100 * lazy:.1f}%, "
              f"in RAM {100 * ram:.1f}%")


if __name__ == "__main__":
    run_reporting_errors(main)
