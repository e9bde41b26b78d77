"""A run's wall time under the speed levers of the evaluation, each alone and together, side by side
with today's defaults in one run (issue 34), and whether the outcomes stay the same.

    python bench/run_speed.py [--policies h3dp,dp] [--task button-press-topdown] [--budget cpu]
                              [--epochs 10] [--levers today,lockstep,overlap,both] [--data data]
                              [--out /tmp/run_speed] [--table results/bench/run_speed.md]

Each lever setting trains the same run (same seed, demos, config but for the lever) for `--epochs`
epochs of the budget, with its evaluations (the untrained one and every `eval_every_epochs`), one
setting after the other:
- today: episodes one after another in each of the two workers (`eval.batch` 1), training stopped
  while they run;
- lockstep: each worker steps its episodes side by side, one batched inference for all of them
  (`eval.batch` 10, each episode's noise from its own seed);
- overlap: training goes on while the workers evaluate a snapshot of the weights (`eval.overlap`);
- both.
Training is the same arithmetic under every setting (the weights are compared), so each evaluation
rolls out the same weights on the same seeds: the table counts the episodes whose outcome (success)
and length match today's. Prints and writes one table: wall seconds of the whole run, of training
epochs and of evaluations, their ratios to today's, and the outcome agreement. Numbers of this one
run on this machine, never asserted on; nothing else may run beside it.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import shutil
import time
from pathlib import Path

import torch

from harness import registry
from harness.atomic import write_text_atomic
from harness.jobs.plan import run_config
from harness.jobs.runner import run_one
from harness.runs import Evaluation, load_finished

LEVERS = {"today": {"batch": 1, "overlap": False}, "lockstep": {"batch": 10, "overlap": False},
          "overlap": {"batch": 1, "overlap": True}, "both": {"batch": 10, "overlap": True}}


def lever_config(config, epochs: int, batch: int, overlap: bool):
    train = dataclasses.replace(config.train, epochs=epochs)
    return dataclasses.replace(config, train=train, eval=dataclasses.replace(config.eval, batch=batch,
                                                                              overlap=overlap))


def outcomes(evaluations: list[Evaluation]) -> dict[tuple[int, int], tuple[bool, int]]:
    return {(row.epoch, episode.seed): (episode.success, episode.length)
            for row in evaluations for episode in row.result.episodes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", default="h3dp,dp")
    parser.add_argument("--suite", default="metaworld")
    parser.add_argument("--task", default="button-press-topdown")
    parser.add_argument("--budget", default="cpu")
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--levers", default=",".join(LEVERS))
    parser.add_argument("--data", type=Path, default=Path("data"))
    parser.add_argument("--out", type=Path, default=Path("/tmp/run_speed"))
    parser.add_argument("--table", type=Path, help="also write the table here (markdown)")
    args = parser.parse_args()
    levers = args.levers.split(",")
    if unknown := [lever for lever in levers if lever not in LEVERS]:
        raise SystemExit(f"error: --levers: unknown {', '.join(unknown)}; known: {', '.join(LEVERS)}")
    if levers[0] != "today":
        raise SystemExit("error: --levers must start with today (the ratios' reference)")
    if args.epochs < 1:
        raise SystemExit("error: --epochs must be at least 1")
    suite = registry.get("suites", args.suite)()
    suite.check_task(args.task)
    configs = {(policy, lever): lever_config(run_config(args.budget, suite, args.task, policy, {}, None, None),
                                             args.epochs, **LEVERS[lever])
               for policy in args.policies.split(",") for lever in levers}  # a bad policy fails before any work
    lines = [f"# Run wall time under the evaluation's speed levers ({time.strftime('%Y-%m-%d')})", "",
             f"`python bench/run_speed.py --policies {args.policies} --task {args.task} --budget {args.budget} "
             f"--epochs {args.epochs}`; torch {torch.__version__}, {torch.get_num_threads()} threads, "
             f"{platform.processor() or platform.machine()}; each setting run one after the other in this one run.",
             "", "| policy | lever | run (s) | x today | epochs (s) | x today | evaluations (s) | x today "
             "| same outcome and length | same outcome | final weights equal | success per evaluation |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for policy in args.policies.split(","):
        reference = None
        for lever in levers:
            out = args.out / lever
            shutil.rmtree(out / args.suite / args.task / policy, ignore_errors=True)
            started = time.perf_counter()
            run_one(suite, args.task, configs[policy, lever], 0, out, args.data, progress=False)
            wall = time.perf_counter() - started
            finished = load_finished(out / args.suite / args.task / policy / args.budget / "seed_0")
            evaluated = finished.run_dir.evaluations()
            epochs = sum(row.seconds for row in finished.run_dir.epochs())
            evaluations = sum(row.result.seconds for row in evaluated)
            weights = torch.load(finished.run_dir.weights, weights_only=True)
            if reference is None:
                reference = (wall, epochs, evaluations, outcomes(evaluated), weights)
            same = outcomes(evaluated)
            both = sum(same[key] == value for key, value in reference[3].items())
            success = sum(same[key][0] == value[0] for key, value in reference[3].items())
            equal = all(torch.equal(weights[k], reference[4][k]) for k in weights)
            rates = " / ".join(f"{100 * row.result.success_rate:.0f}%" for row in evaluated)
            row = (f"| {policy} | {lever} | {wall:.0f} | {reference[0] / wall:.2f} | {epochs:.0f} | "
                   f"{reference[1] / epochs:.2f} | {evaluations:.0f} | {reference[2] / evaluations:.2f} | "
                   f"{both}/{len(reference[3])} | {success}/{len(reference[3])} | {'yes' if equal else 'no'} "
                   f"| {rates} |")
            lines.append(row)
            print(row, flush=True)
    lines += ["", "Evaluations' seconds overlap the epochs' under `overlap`: there the run's wall is the measure."]
    if args.table:
        write_text_atomic(args.table, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
