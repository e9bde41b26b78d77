"""`harness bench inference`: closed-loop control rate (environment steps per second, rendering
included) of each policy, synchronous vs asynchronous inference, measured one after another in
one process on this machine, so the numbers compare.

Torch runs `threads` intra-op threads in every mode (default 1: the evaluator's per-worker share of
this 2-core machine). Weights do not change the cost of a forward pass, so policies run at initialisation (DP-DINOv2's
encoder at random initialisation unless its weights are present); episodes run a fixed number of
steps on the suite's evaluation seeds.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from harness import registry, seeding
from harness.atomic import write_text_atomic
from harness.budgets import resolve, with_options
from harness.evaluate.executors import ChunkActor, Execution

MODES = (Execution(), Execution(asynchronous=True), Execution(asynchronous=True, temporal_ensemble=0.01))


def _timed_steps(env, act, seed: int, steps: int) -> float:
    """Seconds for `steps` environment steps (re-resetting after a success), excluding the reset."""
    obs = env.reset(seed)
    started, done = time.perf_counter(), 0
    while done < steps:
        obs, success, _ = env.step(act(obs))
        done += 1
        if success:
            paused = time.perf_counter()
            obs = env.reset(seed)
            started += time.perf_counter() - paused
    return time.perf_counter() - started


def bench_inference(suite_name: str, task: str, policies: list[str], budget: str, steps: int,
                    options: dict, out: Path, threads: int = 1, progress: bool = True,
                    device: str = "cpu") -> pd.DataFrame:
    import numpy as np
    import torch

    from harness.devices import resolve_device

    torch_device = resolve_device(device)

    # Fixed, so sync and async compare: small models run slower, not faster, on several sleeping
    # OpenMP threads (measured here: DP's sync inference 65 ms with 2 threads, 18 ms with 1).
    torch.set_num_threads(threads)
    from harness.policy_factory import build_policy, policy_context

    suite = registry.get("suites", suite_name)()
    suite.check_task(task)
    seed = seeding.eval_episode_seed(0, 0)
    rows = []
    for name in tqdm(policies, desc="policies", disable=not progress):
        config = with_options(resolve(budget, suite.name, name, suite.group_of(task)), options)
        env = suite.make_env(task, image_size=tuple(config.image_size), camera=config.camera)
        try:
            proprio_dim = env.reset(seed)["proprio"].shape[0]
            context = policy_context(config, suite.config, env.action_dim, proprio_dim)
            torch.manual_seed(0)
            policy = build_policy(config, context)
            policy.fit_normalizer({k: {"min": -np.ones(d), "max": np.ones(d)}
                                   for k, d in (("action", env.action_dim), ("proprio", proprio_dim))})
            policy.to(torch_device).eval()
            zero = np.zeros(context.action_dim, dtype=np.float32)
            env_seconds = _timed_steps(env, lambda _obs, action=zero: action, seed, steps)
            for execution in MODES:
                actor = ChunkActor(policy, config.horizons, execution, str(torch_device))
                actor.reset()
                _timed_steps(env, actor, seed, 2 * config.horizons.action_horizon)  # warm-up, not counted
                actor.reset()  # also stops the warm-up's worker
                actor.inference_seconds.clear()
                try:
                    seconds = _timed_steps(env, actor, seed, steps)
                finally:
                    actor.close()
                rows.append({"policy": name, "budget": budget, "mode": execution.label(), "fps": steps / seconds,
                             "inference_ms": 1000 * statistics.median(actor.inference_seconds),
                             "predictions": len(actor.inference_seconds), "env_step_ms": 1000 * env_seconds / steps,
                             "action_horizon": config.horizons.action_horizon, "steps": steps,
                             "threads": torch.get_num_threads(), "device": str(torch_device)})
        finally:
            env.close()
    table = pd.DataFrame(rows)
    sync = table[table["mode"] == "sync"].set_index("policy")["fps"]
    table["vs_sync"] = table["fps"] / table["policy"].map(sync)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "inference_speed.csv", table.to_csv(index=False, float_format="%.4g"))
    return table
