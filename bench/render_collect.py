"""Rendering and collection throughput of the Meta-World suite on this machine (numbers, not a test).

    python bench/render_collect.py [--task button-press-topdown] [--frames 200]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from harness import registry
from harness.data.collect import collect


def frames_per_second(env, frames: int, render: bool) -> float:
    env.reset(0)
    started = time.perf_counter()
    done = 0
    while done < frames:
        env.reset(done)
        for _ in range(min(100, frames - done)):
            env.step(np.zeros(env.action_dim, dtype=np.float32))
            done += 1
    return done / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="button-press-topdown")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    suite = registry.get("suites", "metaworld")()
    physics_env = suite.make_env(args.task, render=False)
    physics = frames_per_second(physics_env, args.frames * 5, render=False)
    physics_env.close()
    print(f"physics only: {physics:8.1f} steps/s")
    for size in ((128, 128), (84, 84)):
        env = suite.make_env(args.task, image_size=size)
        rgbd = frames_per_second(env, args.frames, render=True)
        env.close()
        with tempfile.TemporaryDirectory() as tmp:
            result = collect(suite, args.task, args.episodes, 0, Path(tmp) / "d.zarr", image_size=size,
                             progress=False)
        print(f"{size[0]}x{size[1]} RGB-D step+render: {rgbd:6.1f} frames/s; "
              f"collection (expert + render + zarr write): {result.frames / result.seconds:6.1f} frames/s "
              f"({result.frames} frames)")


if __name__ == "__main__":
    main()
