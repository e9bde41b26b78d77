"""The per-step speed levers of a cpu-budget run that leave the computation the same, each beside
today's code in this one run (issue 34): the training step, the batch-1 inference of an evaluation
worker, and the rendering of a frame.

    python bench/step_levers.py [--policies dp,h3dp] [--repeats 8] [--no-compile]

- train step (batch of the budget, torch's threads): eager (today); channels-last weights and
  activations (`Module.to(memory_format=torch.channels_last)`); `torch.compile` of the loss
  (inductor's CPU backend: the step after compilation, and the compilation's own seconds);
- inference (batch 1, one thread, as each evaluation worker runs it): eager (today); every batch-1
  Conv1d on oneDNN's kernel (bench/batch1_conv1d.py); `torch.compile` of the encoder and the U-Net;
  with the largest action difference to today's;
- rendering (Meta-World, 84x84, llvmpipe here): today's frame; without the floor's reflection pass,
  with the share of pixels that then change (a lever only if none do).
Medians of --repeats after warm-up; ratios are today's time over the lever's (>1: faster). Numbers
of this one run on this machine, never asserted on; nothing else may run beside it.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from batch1_conv1d import batch1_conv1d_on_onednn  # bench/ is this script's sys.path[0]
from policy_latency import SUITE, synthetic_batch
from timing import median_seconds, train_step_fn

from harness.budgets import resolve
from harness.policy_factory import build_policy, policy_context


def failure(exc: BaseException) -> str:
    """An exception's class and the first line of its message."""
    return f"{exc.__class__.__name__}: {(str(exc).strip().splitlines() or [''])[0]}"[:200]


def fresh_policy(name: str):
    config = resolve("cpu", "metaworld", name)
    torch.manual_seed(0)
    policy = build_policy(config, policy_context(config, SUITE, 4, 4))
    policy.fit_normalizer({k: {"min": -np.ones(4), "max": np.ones(4)} for k in ("action", "proprio")})
    return config, policy


def train_levers(name: str, repeats: int, compile_: bool) -> list[dict]:
    rows = []
    for lever in ("eager", "channels_last", *(("compile",) if compile_ else ())):
        config, policy = fresh_policy(name)
        if lever == "channels_last":
            policy = policy.to(memory_format=torch.channels_last)
        batch = synthetic_batch(config, config.train.batch_size)
        loss = torch.compile(policy.compute_loss) if lever == "compile" else policy.compute_loss
        step = train_step_fn(policy, lambda loss=loss, batch=batch: loss(batch)[0])
        started = time.perf_counter()
        try:
            step()
        except Exception as exc:  # inductor's failures are the lever's result, not the benchmark's end
            rows.append({"part": "train step", "policy": name, "lever": lever, "error": failure(exc)})
            continue
        first = time.perf_counter() - started
        rows.append({"part": "train step", "policy": name, "lever": lever, "seconds": median_seconds(step, repeats, 1),
                     "first_call_seconds": first})
    return rows


def inference_levers(name: str, repeats: int, compile_: bool) -> list[dict]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    rows = []
    try:
        config, policy = fresh_policy(name)
        policy.eval()
        obs = {k: v[:1] for k, v in synthetic_batch(config, 1).items() if k != "action"}

        def predict():
            torch.manual_seed(0)
            return policy.predict_action(obs)

        with torch.no_grad():
            reference = predict()
            rows.append({"part": "inference b1", "policy": name, "lever": "eager",
                         "seconds": median_seconds(predict, repeats, 2), "max_action_difference": 0.0})
            with batch1_conv1d_on_onednn():
                difference = float((predict() - reference).abs().max())
                rows.append({"part": "inference b1", "policy": name, "lever": "onednn_conv1d",
                             "seconds": median_seconds(predict, repeats, 2), "max_action_difference": difference})
            if compile_:
                for module in ("unet", "encoder"):
                    if hasattr(policy, module):
                        setattr(policy, module, torch.compile(getattr(policy, module)))
                started = time.perf_counter()
                try:
                    difference = float((predict() - reference).abs().max())
                    rows.append({"part": "inference b1", "policy": name, "lever": "compile",
                                 "first_call_seconds": time.perf_counter() - started,
                                 "seconds": median_seconds(predict, repeats, 2), "max_action_difference": difference})
                except Exception as exc:
                    rows.append({"part": "inference b1", "policy": name, "lever": "compile", "error": failure(exc)})
    finally:
        torch.set_num_threads(threads)
    return rows


def render_levers(repeats: int) -> list[dict]:
    import mujoco

    from harness import registry

    env = registry.get("suites", "metaworld")().make_env("button-press-topdown", image_size=(84, 84))
    try:
        env.reset(1_000_000_000)
        camera = env._renderer  # the env's own camera: the frames its observations carry
        today = camera.render()
        rows = [{"part": "render 84x84", "policy": "-", "lever": "today",
                 "seconds": median_seconds(camera.render, 10 * repeats, 3), "changed_pixels": 0.0}]
        reflection = mujoco.mjtRndFlag.mjRND_REFLECTION
        camera._scene.flags[reflection] = 0
        try:
            changed = float((camera.render()[0] != today[0]).any(-1).mean())
            rows.append({"part": "render 84x84", "policy": "-", "lever": "no_reflection",
                         "seconds": median_seconds(camera.render, 10 * repeats, 3), "changed_pixels": changed})
        finally:
            camera._scene.flags[reflection] = 1
    finally:
        env.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", default="dp,h3dp")
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument("--no-compile", action="store_true", help="skip torch.compile (minutes of compilation)")
    args = parser.parse_args()
    print(f"# torch {torch.__version__}, {torch.get_num_threads()} threads", flush=True)
    rows = []
    for name in args.policies.split(","):
        rows += train_levers(name, args.repeats, not args.no_compile)
        rows += inference_levers(name, args.repeats, not args.no_compile)
    rows += render_levers(args.repeats)
    today = {(row["part"], row["policy"]): row["seconds"] for row in rows if row["lever"] in ("eager", "today")}
    for row in rows:
        if "seconds" in row:
            row["today_over_lever"] = today[row["part"], row["policy"]] / row["seconds"]
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
