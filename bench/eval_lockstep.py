"""Evaluation wall time, one episode after another vs episodes in lockstep (`eval.batch`), on the
weights of one finished run and the same evaluation seeds.

    python bench/eval_lockstep.py --run RUN_DIR [--episodes 20] [--batches 1,10] [--workers 1]

Each batch size evaluates the same episodes with the run's own settings otherwise. Prints wall
seconds, the ratio to the first batch size, the success rate, and how many episodes ended at the
same step as under the first batch size (batching changes floating-point rounding only, which a
closed loop may or may not amplify). Numbers of this one run, never asserted on.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from harness.evaluate.evaluator import Evaluator
from harness.runs import load_finished


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--batches", default="1,10")
    parser.add_argument("--workers", type=int, default=1, help="1: in-process, no pool start-up in the timing")
    args = parser.parse_args()
    finished = load_finished(args.run)
    record = finished.record
    rows = []
    for batch in (int(b) for b in args.batches.split(",")):
        config = dataclasses.replace(record.config, eval=dataclasses.replace(record.config.eval, batch=batch,
                                                                             workers=args.workers))
        evaluator = Evaluator(config, finished.suite, record.identity.task, finished.context, record.identity.seed,
                              finished.run_dir)
        try:
            evaluator.evaluate(finished.policy, 1)  # builds the envs (and the pool) outside the timing
            started = time.perf_counter()
            result = evaluator.evaluate(finished.policy, args.episodes)
            seconds = time.perf_counter() - started
        finally:
            evaluator.close()
        rows.append((batch, seconds, result))
    base_seconds, base = rows[0][1], rows[0][2]
    print(f"{record.identity.task} {record.identity.policy} seed {record.identity.seed}, {args.episodes} episodes, "
          f"{args.workers} worker(s)")
    print("| eval.batch | wall (s) | vs batch " + str(rows[0][0]) + " | success | same episode lengths |")
    print("|---|---|---|---|---|")
    for batch, seconds, result in rows:
        same = sum(a.length == b.length and a.success == b.success
                   for a, b in zip(base.episodes, result.episodes, strict=True))
        print(f"| {batch} | {seconds:.1f} | {base_seconds / seconds:.2f}x | {100 * result.success_rate:.0f}% | "
              f"{same}/{len(result.episodes)} |")


if __name__ == "__main__":
    main()
