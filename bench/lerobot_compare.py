"""Our DP against LeRobot's DiffusionPolicy at one configuration, on this machine, in one run.

    python bench/lerobot_compare.py --lerobot-python /path/to/lerobot-venv/bin/python \
        [--sizes small,large] [--rounds 3] [--repeats 10] [--out results/bench]

The configuration is Diffusion Policy's image policy as both codebases build it: ResNet-18 with
GroupNorm and 32 spatial-softmax keypoints, 84x84 images cropped to 76x76, T_o 2, horizon 16,
T_a 8, DDIM with 100 training and 10 inference steps, U-Net kernel 5 and step embedding 128, down
dims (64, 128, 256) ("small") or (256, 512, 1024) ("large"); batch 64, AdamW. Measured: the median
train step (forward, backward, optimiser step) as samples/s, and the median batch-1 chunk latency
(one observation to one sampled action chunk).

LeRobot pins another torch, so its side runs in its own virtual environment (`bash
bench/lerobot_env.sh DIR` makes one) through `bench/lerobot_side.py`; ours runs in a subprocess of this Python too,
and the two alternate, round after round, so the machine's load falls on both alike. Without a
LeRobot Python (`--lerobot-python` or $LEROBOT_PYTHON) it prints one line saying so and stops.

Prints numbers and their ratios measured in this one run; it asserts nothing about them.
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIZES = {"small": (64, 128, 256), "large": (256, 512, 1024)}


def spec_for(size: str, args: argparse.Namespace) -> dict:
    """What both sides build, in one place."""
    return {"down_dims": list(SIZES[size]), "obs_steps": 2, "horizon": 16, "action_steps": 8, "image": 84,
            "crop": 76, "keypoints": 32, "kernel_size": 5, "step_embed_dim": 128, "state_dim": 4, "action_dim": 4,
            "train_timesteps": 100, "inference_steps": 10, "batch": args.batch, "repeats": args.repeats,
            "warmup": 2, "threads": args.threads}


def build_ours(spec: dict):
    """Our DP at `spec` with a synthetic training batch and a batch-1 observation: (policy, batch, obs)."""
    import numpy as np
    import torch

    from harness.budgets import load_budget, resolve
    from harness.policy_factory import build_policy, policy_context
    from harness.suites.base import SuiteConfig

    torch.set_num_threads(spec["threads"])
    torch.manual_seed(0)
    budget = copy.deepcopy(load_budget("cpu"))
    defaults = budget["defaults"]
    defaults["image_size"] = [spec["image"], spec["image"]]
    defaults["horizons"] = {"obs": spec["obs_steps"], "action": spec["action_steps"], "pred": spec["horizon"]}
    defaults["diffusion"] = {"train_timesteps": spec["train_timesteps"], "inference_timesteps": spec["inference_steps"],
                             "sampler": "ddim", "prediction_type": "epsilon"}
    defaults["train"]["batch_size"] = spec["batch"]
    # Our keypoint count is robomimic's 32 (policies/common/vision.py, KEYPOINTS), not an option: the
    # spec's `keypoints` sets LeRobot's and, as LeRobot does, the feature size after the keypoints.
    if spec["keypoints"] != 32:
        raise SystemExit("error: our DP's spatial softmax has 32 keypoints; the spec must say 32")
    defaults["policies"]["dp"] = {"encoder": "resnet18", "feature_dim": 2 * spec["keypoints"],
                                  "crop_fraction": spec["crop"] / spec["image"], "down_dims": spec["down_dims"],
                                  "kernel_size": spec["kernel_size"], "step_embed_dim": spec["step_embed_dim"]}
    config = resolve(budget, "metaworld", "dp")
    policy = build_policy(config, policy_context(config, SuiteConfig.packaged("metaworld"), spec["action_dim"],
                                                 spec["state_dim"]))
    policy.fit_normalizer({key: {"min": -np.ones(spec[dim]), "max": np.ones(spec[dim])}
                           for key, dim in (("action", "action_dim"), ("proprio", "state_dim"))})
    b, t_o, t_p, size = spec["batch"], spec["obs_steps"], spec["horizon"], spec["image"]
    batch = {"rgb": torch.randint(0, 255, (b, t_o, size, size, 3), dtype=torch.uint8),
             "proprio": torch.randn(b, t_o, spec["state_dim"]),
             "action": torch.rand(b, t_p, spec["action_dim"]) * 2 - 1}
    obs = {"rgb": batch["rgb"][:1], "proprio": batch["proprio"][:1]}
    return policy, batch, obs


def measure_ours(spec: dict) -> dict:
    """Our DP at `spec`, timed as lerobot_side.py times LeRobot's."""
    import torch
    from timing import time_training_and_chunk  # bench/ is this script's sys.path[0]

    policy, batch, obs = build_ours(spec)
    step, chunk = time_training_and_chunk(policy, lambda: policy.compute_loss(batch)[0],
                                          lambda: policy.predict_action(obs), spec)
    return {"side": "ours", "torch": torch.__version__, "threads": torch.get_num_threads(), "train_step_s": step,
            "chunk_s": chunk, "parameters": sum(p.numel() for p in policy.parameters())}


def run_side(python: str, script: Path, spec: dict, extra: list[str]) -> dict:
    proc = subprocess.run([python, str(script), *extra, json.dumps(spec)], capture_output=True, text=True,
                          env={**os.environ, "OMP_WAIT_POLICY": "PASSIVE"})
    if proc.returncode != 0:
        raise SystemExit(f"error: {script.name} {' '.join(extra)} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--lerobot-python", default=os.environ.get("LEROBOT_PYTHON"),
                        help="the Python of a virtual environment with lerobot (default: $LEROBOT_PYTHON)")
    parser.add_argument("--sizes", default="small,large")
    parser.add_argument("--rounds", type=int, default=3, help="alternations of the two sides per size")
    parser.add_argument("--repeats", type=int, default=10, help="timed steps per side and round (median)")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--threads", type=int, default=os.cpu_count())
    parser.add_argument("--out", help="a folder for lerobot_compare.csv")
    parser.add_argument("--side", choices=["ours"], help=argparse.SUPPRESS)  # one side, in a subprocess
    parser.add_argument("spec", nargs="?", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.side == "ours":
        print(json.dumps(measure_ours(json.loads(args.spec))))
        return
    sizes = args.sizes.split(",")
    if unknown := [s for s in sizes if s not in SIZES]:
        raise SystemExit(f"error: --sizes: unknown {', '.join(unknown)}; known: {', '.join(SIZES)}")
    if not args.lerobot_python:
        print("skipped: no LeRobot environment given (--lerobot-python or $LEROBOT_PYTHON; "
              "`bash bench/lerobot_env.sh DIR` makes one)")
        return
    if not Path(args.lerobot_python).is_file():
        raise SystemExit(f"error: --lerobot-python {args.lerobot_python} is not a file")
    rows = []
    for size in sizes:
        spec = spec_for(size, args)
        samples: dict[str, list[dict]] = {"ours": [], "lerobot": []}
        for round_index in range(args.rounds):
            sides = [("ours", sys.executable, HERE / "lerobot_compare.py", ["--side", "ours"]),
                     ("lerobot", args.lerobot_python, HERE / "lerobot_side.py", [])]
            for name, python, script, extra in sides if round_index % 2 == 0 else sides[::-1]:
                started = time.perf_counter()
                samples[name].append(run_side(python, script, spec, extra))
                print(f"{size} round {round_index + 1}/{args.rounds} {name}: train step "
                      f"{samples[name][-1]['train_step_s']:.3f} s, chunk {samples[name][-1]['chunk_s']:.3f} s "
                      f"({time.perf_counter() - started:.0f} s)", flush=True)
        ours, theirs = ({key: statistics.median(s[key] for s in samples[name]) for key in ("train_step_s", "chunk_s")}
                        for name in ("ours", "lerobot"))
        rows.append({"size": size, "down_dims": "x".join(map(str, SIZES[size])),
                     "ours_train_samples_per_s": spec["batch"] / ours["train_step_s"],
                     "lerobot_train_samples_per_s": spec["batch"] / theirs["train_step_s"],
                     "train_throughput_ratio": theirs["train_step_s"] / ours["train_step_s"],
                     "ours_chunk_ms": 1000 * ours["chunk_s"], "lerobot_chunk_ms": 1000 * theirs["chunk_s"],
                     "chunk_latency_ratio": ours["chunk_s"] / theirs["chunk_s"],
                     "ours_parameters": samples["ours"][0]["parameters"],
                     "lerobot_parameters": samples["lerobot"][0]["parameters"],
                     "ours_torch": samples["ours"][0]["torch"], "lerobot_torch": samples["lerobot"][0]["torch"],
                     "lerobot_version": samples["lerobot"][0]["version"], "threads": samples["ours"][0]["threads"],
                     "lerobot_threads": samples["lerobot"][0]["threads"],
                     "batch": spec["batch"], "rounds": args.rounds, "repeats": args.repeats})
    print("\n| size | train samples/s, ours | LeRobot | ours / LeRobot (goal >= 2) | chunk ms, ours | LeRobot "
          "| ours / LeRobot (goal <= 0.5) | parameters, ours / LeRobot |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['size']} ({r['down_dims']}) | {r['ours_train_samples_per_s']:.1f} | "
              f"{r['lerobot_train_samples_per_s']:.1f} | {r['train_throughput_ratio']:.2f}x | "
              f"{r['ours_chunk_ms']:.0f} | {r['lerobot_chunk_ms']:.0f} | {r['chunk_latency_ratio']:.2f}x | "
              f"{r['ours_parameters'] / 1e6:.2f}M / {r['lerobot_parameters'] / 1e6:.2f}M |")
    first = rows[0]
    print(f"torch {first['ours_torch']} (ours) and {first['lerobot_torch']} (lerobot {first['lerobot_version']}), "
          f"{first['threads']} threads (ours) and {first['lerobot_threads']} (LeRobot), "
          f"batch {first['batch']}, medians of {args.repeats} steps over "
          f"{args.rounds} alternating rounds")
    if args.out:
        from harness.atomic import write_text_atomic

        path = Path(args.out) / "lerobot_compare.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(path, text.getvalue())
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
