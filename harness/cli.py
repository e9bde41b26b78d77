"""The `harness` command line. Every user-facing failure is one `error:` line and a non-zero exit."""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

import yaml

from harness import registry, seeding
from harness.atomic import ensure_output_dir
from harness.budgets import BUDGET_NAMES
from harness.devices import DEVICE_CHOICES, PRECISIONS, check_device_spec, resolve_device
from harness.errors import HarnessError
from harness.jobs import BACKENDS as BACKEND_NAMES
from harness.report.comparisons import TABLE_NAMES
from harness.schema import load_yaml
from harness.suites.base import DEFAULT_BUDGET, DEFAULT_POLICIES
from harness.train.loggers import LOGGERS


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad flag as one `error:` line (no usage block), exit 2."""

    def error(self, message: str):
        raise HarnessError(f"{self.prog}: {message}")


def _count(minimum: int, maximum: int):
    """An argparse type: an integer in [minimum, maximum], named in the error."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"must be in [{minimum}, {maximum}], got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def _number(minimum: float):
    """An argparse type: a finite number of at least `minimum` (float() reads "nan" and "inf")."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (math.isfinite(value) and value >= minimum):
            raise argparse.ArgumentTypeError(f"must be a finite number of at least {minimum:g}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def _device(text: str) -> str:
    try:
        return check_device_spec(text)
    except HarnessError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _suite(name: str):
    return registry.get("suites", name)()


def _image_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        height, width = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise HarnessError(f"--image-size must look like 128x128 (height x width), got {text!r}") from None
    if height < 8 or width < 8:
        raise HarnessError(f"--image-size must be at least 8x8, got {text!r}")
    return height, width


BUDGET_CHOICES = " | ".join(BUDGET_NAMES) + " | a budget .yaml"
# Upper bounds that keep a typo from planning a job no machine holds (the paper: 3 seeds, 20 episodes).
MAX_SEEDS_PER_RUN = 100
MAX_EPISODES = seeding.EPISODES_PER_SEED


def cmd_list(args: argparse.Namespace) -> int:
    listing: dict[str, object] = {"suites": {}, "policies": {}, "experts": {}}
    for name in registry.names("suites"):
        suite = _suite(name)
        listing["suites"][name] = {"groups": suite.config.groups, "paper_groups": suite.config.paper_groups,
                                   "source": registry.entry_point_source("suites", name)}
    for kind in ("policies", "experts"):
        for name in registry.names(kind):
            try:
                doc = (registry.get(kind, name).__doc__ or "").strip().splitlines()
                description = doc[0] if doc else ""
            except HarnessError as exc:  # listed even when its heavy dependency is not installed
                description = f"(unavailable here: {exc})"
            listing[kind][name] = {"source": registry.entry_point_source(kind, name), "description": description}
    from harness.budgets import variants

    listing["variants"] = variants()
    if args.json:
        print(json.dumps(listing, indent=2))
        return 0
    print("suites:")
    for name, info in listing["suites"].items():
        print(f"  {name}  (from {info['source']})")
        for group, tasks in info["groups"].items():
            tag = " [paper]" if group in info["paper_groups"] else ""
            print(f"    {group}{tag} ({len(tasks)}): {', '.join(tasks)}")
    for kind in ("policies", "experts"):
        print(f"{kind}:")
        if not listing[kind]:
            print("  (none)")
        for name, info in listing[kind].items():
            print(f"  {name:22s} {info['description']}  (from {info['source']})")
    print("variants (ablations):")
    for name, info in listing["variants"].items():
        print(f"  {name:22s} {info['label']}: {info['policy']} with {info['options']}")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from harness.doctor import run_doctor

    return run_doctor()


def cmd_collect(args: argparse.Namespace) -> int:
    from harness.data.collect import collect

    suite = _suite(args.suite)
    result = collect(suite, args.task, args.episodes, args.seed, Path(args.out), expert_name=args.expert,
                     overwrite=args.overwrite, image_size=_image_size(args.image_size), camera=args.camera,
                     progress=not args.quiet)
    print(f"wrote {result.out}: {result.stats.successes} demos, {result.frames} frames in "
          f"{result.seconds:.1f} s ({result.frames / result.seconds:.1f} frames/s)")
    if args.preview:
        from harness.data.demo_store import DemoDataset
        from harness.data.preview import write_preview

        preview = write_preview(DemoDataset(result.out), result.out.with_name(f"{result.out.name}.preview.png"))
        print(f"preview: {preview}")
    print(result.summary_line())
    return 0


def cmd_import_robomimic(args: argparse.Namespace) -> int:
    from harness.data.robomimic_import import import_robomimic

    result = import_robomimic(_suite("robosuite"), Path(args.file), Path(args.out), overwrite=args.overwrite,
                              image_size=_image_size(args.image_size), camera=args.camera,
                              max_demos=args.max_demos, progress=not args.quiet)
    print(f"wrote {result.out}: {result.demos} {result.task} demos ({result.successes} end in success), "
          f"{result.frames} frames in {result.seconds:.1f} s; dataset hash {result.content_hash}")
    return 0


def cmd_import_maniskill(args: argparse.Namespace) -> int:
    from harness.data.maniskill_import import import_maniskill

    result = import_maniskill(_suite("maniskill"), Path(args.file), Path(args.out), task=args.task,
                              overwrite=args.overwrite, image_size=_image_size(args.image_size), camera=args.camera,
                              max_demos=args.max_demos, progress=not args.quiet)
    print(f"wrote {result.out}: {result.demos} {result.task} demos ({result.successes} end in success), "
          f"{result.frames} frames in {result.seconds:.1f} s; dataset hash {result.content_hash}")
    return 0


def _hyperparameter(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, load_yaml(value, f"--hp {key}")
    except HarnessError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    except yaml.YAMLError as exc:
        raise argparse.ArgumentTypeError(f"{key}: {value!r} is not a YAML value") from exc


def cmd_expert_train(args: argparse.Namespace) -> int:
    suite = _suite(args.suite)
    suite.check_task(args.task)
    name = f"{suite.name}-rl"  # the suite's RL expert, as `harness collect --expert <suite>-rl` names it
    train = getattr(registry.get("experts", name), "train", None)
    if train is None:
        raise HarnessError(f"expert {name} is not one `harness expert train` can train")
    record = train(suite, args.task, args.algo, args.steps, seed=args.seed, n_envs=args.envs,
                   eval_every=args.eval_every, eval_episodes=args.eval_episodes, hyperparameters=dict(args.hp),
                   out=Path(args.out) if args.out else None, restart=args.restart, progress=not args.quiet)
    print(f"expert {record.algorithm} on {suite.name}/{args.task}: best success "
          f"{100 * record.success:.1f}% over {args.eval_episodes} selection episodes (the agent of step "
          f"{record.expert_steps}) after {record.steps} steps ({record.train_seconds / 60:.1f} min)")
    return 0


def cmd_expert_success(args: argparse.Namespace) -> int:
    from harness.report.expert_table import write_expert_table

    suite = _suite(args.suite)
    tasks = suite.resolve_tasks(args.tasks)
    from harness.jobs.plan import expert_reasons

    missing = expert_reasons(suite, tasks)  # every task's expert, before the first is measured
    if missing:
        raise HarnessError(f"no expert for {', '.join(missing)} here: {next(iter(missing.values()))}")
    ensure_output_dir(Path(args.out), "--out")
    write_expert_table(suite, tasks, args.episodes, args.seed, Path(args.out))
    return 0


def _run_locations(args: argparse.Namespace) -> None:
    ensure_output_dir(Path(args.out), "--out")
    ensure_output_dir(Path(args.data), "--data")


def cmd_train(args: argparse.Namespace) -> int:
    from harness.jobs import plan
    from harness.jobs.runner import run_one
    from harness.policy_factory import policy_config

    suite = _suite(args.suite)
    plan.check_policies(args.policy)
    options = plan.check_options(args.option, [args.policy])
    config = plan.run_config(args.budget, suite, suite.check_task(args.task), args.policy, options, args.camera,
                             args.precision)
    resolve_device(args.device)
    policy_config(config)  # a bad policy option fails here, before any work
    _run_locations(args)
    run_one(suite, args.task, config, args.seed, Path(args.out), Path(args.data), progress=not args.quiet,
            logger=args.logger, restart=args.restart, verify=args.verify, device=args.device)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from harness.budgets import budget_resources
    from harness.jobs import backends, grid, plan
    from harness.policy_factory import policy_config
    from harness.report.console import ran_table, where_lines
    from harness.report.write import write_report
    from harness.runs import RunDir

    started = time.perf_counter()
    suites, skipped = plan.select_suites(args.suite)
    default_budget, default_policies = plan.run_defaults(suites)
    policies = plan.check_policies(args.policies or ",".join(default_policies))
    if args.policies is None:
        print(f"policies: {','.join(policies)} (default: {plan.default_policies_phrase(default_policies)}; "
              "--policies to choose)")
    options = plan.check_options(args.option, policies)
    seeds = plan.seed_range(args.first_seed, args.seeds)
    budget = args.budget or default_budget
    if args.budget is None:
        print(f"budget: {budget} (default; --budget paper for the paper's settings, a GPU/cluster job)")
    tasks = {suite.name: plan.runnable_tasks(suite, suite.resolve_tasks(args.tasks) if args.tasks
                                             else suite.paper_tasks, skipped) for suite in suites}
    jobs = plan.train_jobs(suites, tasks, policies, seeds, budget, options, args.camera, args.precision)
    if not jobs and skipped:
        raise HarnessError("nothing to run here: " + "; ".join(f"{what}: {why}" for what, why in skipped))
    for config in {job.config.hash(): job.config for job in jobs}.values():
        policy_config(config)  # a bad policy option fails here, before any work
    resources = budget_resources(budget)
    backend = backends.make_backend(args.backend, args.address, args.ray_cpus)
    plan = grid.Grid(jobs, skipped)
    out, data = Path(args.out), Path(args.data)
    print(f"{len(jobs)} runs: suites {','.join(s.name for s in suites) or '(none)'}; policies {','.join(policies)}; "
          f"seeds {seeds}; budget {budget}; backend {backend.name}; results in {out}")
    # Which tasks, per suite: a suite's paper tasks without an expert or assets here are among `skipped`.
    print("tasks: " + "; ".join(f"{suite} {','.join(names)}" for suite, names in tasks.items() if names))
    if args.dry_run:
        print("\n".join(grid.describe(plan, out, data, resources.train.gpus)))
        return 0
    resolve_device(args.device)
    _run_locations(args)
    for what, why in skipped:
        print(f"skipped: {what}: {why}")
    settings = backends.JobSettings(out, data, device=args.device, logger=args.logger, restart=args.restart,
                                    verify=args.verify)
    outcomes = backend.run(plan, settings, resources, progress=not args.quiet)
    report_dir = out / "report"
    if any(status == "done" for status, _ in outcomes.values()) or report_dir.exists():
        write_report(out, report_dir)
    print("\n".join(grid.summary(plan, outcomes, out)))
    # This command's runs, finished now or before under the same config (a record another config
    # left behind, which a mismatch refused to touch, is not one of them).
    finished = [record for job in plan.train for record in [RunDir.of(out, job.identity).record()]
                if record is not None and record.finished_ok and record.config_hash == job.config.hash()]
    if finished:
        print(f"\nwhat ran ({(time.perf_counter() - started) / 60:.1f} min in all):")
        print(ran_table(finished) + "\n".join(where_lines(report_dir)))
    failed = [message for status, message in outcomes.values() if status == "failed"]
    if failed:
        raise HarnessError(f"{len(failed)} of {len(jobs)} runs failed (first: {failed[0]}); each is listed above, "
                           "with its run.json (error and traceback inside) where it began")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from harness.evaluate.executors import Execution
    from harness.evaluate.rerun import evaluate_run

    if args.asynchronous and args.batch is not None and args.batch > 1:
        raise HarnessError("--batch runs episodes in lockstep, which needs synchronous inference; drop --async")
    from harness.budgets import parse_options

    execution = Execution(asynchronous=args.asynchronous, temporal_ensemble=args.temporal_ensemble)
    evaluate_run(Path(args.run), args.episodes, args.workers, videos=args.videos, execution=execution,
                 device=args.device, batch=args.batch, options=parse_options(args.option))
    return 0


def cmd_bench_inference(args: argparse.Namespace) -> int:
    from harness.evaluate.speed import bench_inference
    from harness.jobs.plan import check_options, check_policies
    from harness.report.markdown import to_markdown

    policies = check_policies(args.policies)
    resolve_device(args.device)
    ensure_output_dir(Path(args.out), "--out")
    options = check_options(args.option, policies)
    table = bench_inference(args.suite, args.task, policies, args.budget, args.steps, options, Path(args.out),
                            threads=args.threads, progress=not args.quiet, device=args.device)
    print(to_markdown(table[["policy", "mode", "fps", "vs_sync", "inference_ms", "env_step_ms"]]))
    print(f"wrote {Path(args.out) / 'inference_speed.csv'}")
    return 0


def cmd_analyze_spectrum(args: argparse.Namespace) -> int:
    from harness.report.spectrum import analyze_spectrum

    if args.out:
        ensure_output_dir(Path(args.out), "--out")
    analyze_spectrum(Path(args.run), Path(args.out) if args.out else None, args.samples)
    return 0


def cmd_analyze_reliance(args: argparse.Namespace) -> int:
    from harness.report.input_reliance import analyze_reliance

    analyze_reliance(Path(args.run), args.device)
    return 0


def cmd_analyze_fit(args: argparse.Namespace) -> int:
    from harness.budgets import parse_options
    from harness.report.offline_fit import analyze_fit

    analyze_fit(Path(args.run), args.device, args.seed, parse_options(args.option))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from harness.report.write import write_report

    names = None if args.all or not args.table else [n for spec in args.table for n in spec.split(",") if n]
    if args.older_code and not args.ci:
        raise HarnessError("--older-code widens --ci's intervals and figure: give --ci too")
    ensure_output_dir(Path(args.out), "--out")
    write_report(Path(args.runs), Path(args.out), names, compare_paper=args.compare_paper, ci=args.ci,
                 older_code=args.older_code)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from harness.runs import export_records, plan_export

    plan = plan_export(Path(args.runs), Path(args.into))
    if not args.dry_run:
        ensure_output_dir(Path(args.into), "--into")
        export_records(plan)
    copied = "would copy" if args.dry_run else "copied"
    for run in plan.runs:
        print(f"{copied} {len(run.files)} file(s): {run.destination}" if run.files else f"unchanged: {run.destination}")
    for where, why in plan.left_out:
        print(f"left out ({why}): {where}")
    print(f"{sum(1 for run in plan.runs if run.files)} of {len(plan.runs)} finished runs {copied} into {args.into}; "
          f"`harness report --runs {args.into}` reads them (no weights: `harness eval` needs the run's own folder)")
    return 0


def _add_import_options(p: argparse.ArgumentParser) -> None:
    """What every importer of recorded demonstrations takes besides its file."""
    p.add_argument("--out", required=True, help="output directory (a .zarr store)")
    p.add_argument("--max-demos", type=_count(1, MAX_EPISODES), help="import only the first N demos")
    p.add_argument("--image-size", help="HxW, e.g. 84x84 (default: the suite's)")
    p.add_argument("--camera", help="camera name (default: the suite's)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_run_location(p: argparse.ArgumentParser) -> None:
    p.add_argument("--option", action="append", metavar="POLICY.KEY=VALUE",
                   help="a policy option over the budget's, e.g. dp_dinov2.weights=random (repeatable)")
    p.add_argument("--device", type=_device, default="auto", help=f"{DEVICE_CHOICES} (default auto: CUDA when present)")
    p.add_argument("--out", default="runs", help="results store root (default: runs)")
    p.add_argument("--data", default="data", help="demo dataset cache (default: data)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--precision", choices=PRECISIONS, default=None,
                   help="autocast precision of the forward pass (default: the budget's train.precision; changes "
                        "the config hash); weights, loss and EMA stay fp32")
    p.add_argument("--camera", help="a camera of the suite for demos and evaluation, e.g. corner2-dp3 "
                   "(3D Diffusion Policy's placement; default: the suite's)")
    p.add_argument("--restart", action="store_true",
                   help="start a run afresh when its directory holds a run under another config (deletes its "
                        "checkpoint and record)")
    p.add_argument("--no-verify", dest="verify", action="store_false",
                   help="skip re-hashing a cached demo store before training (for huge stores)")
    p.add_argument("--logger", choices=LOGGERS, default="none",
                   help="mirror metrics to a dashboard: tensorboard or wandb (offline unless WANDB_MODE says "
                        "otherwise); the run's JSON Lines logs are always written (default: none)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="harness", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="suites (tasks, groups), policies and experts")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("doctor", help="check the simulators and the headless GL backend")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("collect", help="collect expert demonstrations into a zarr demo store")
    p.add_argument("--suite", required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=_count(1, MAX_EPISODES), default=50, help="successful demos to keep (paper: 50)")
    p.add_argument("--seed", type=_count(0, seeding.MAX_SEED), default=0)
    p.add_argument("--out", required=True, help="output directory (a .zarr store)")
    p.add_argument("--expert", help="expert name (default: the suite's)")
    p.add_argument("--image-size", help="HxW, e.g. 84x84 (default: the paper's for the suite)")
    p.add_argument("--camera", help="camera name (default: the suite's)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--preview", action="store_true", help="also write OUT.preview.png (rgb, depth, point clouds)")
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("import-robomimic", help="replay a robomimic HDF5 file to RGB-D into a demo store "
                                                "(robosuite suite)")
    p.add_argument("file", help="robomimic .hdf5 (data/demo_N/{actions,states}, env_args)")
    _add_import_options(p)
    p.set_defaults(func=cmd_import_robomimic)

    p = sub.add_parser("import-maniskill", help="replay a ManiSkill trajectory file (.h5 with its .json) to RGB-D "
                                                "into a demo store (maniskill suite)")
    p.add_argument("file", help="ManiSkill trajectory .h5 (traj_N/{actions,env_states}); its .json beside it")
    p.add_argument("--task", help="the suite task it demonstrates, where its environment is several "
                                  "(PegInsertionSide-grasp or -align)")
    _add_import_options(p)
    p.set_defaults(func=cmd_import_maniskill)

    p = sub.add_parser("expert", help="RL experts (stable-baselines3)")
    expert = p.add_subparsers(dest="expert_command", required=True)
    p = expert.add_parser("train", help="train an RL expert on a task's state observation and dense reward")
    p.add_argument("--suite", required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--algo", choices=("ppo", "sac", "tqc"), default="ppo")
    p.add_argument("--steps", type=_count(1, 10**9), required=True, help="environment steps in all")
    p.add_argument("--seed", type=_count(0, seeding.MAX_SEED), default=0)
    p.add_argument("--envs", type=_count(1, 64), default=1, help="vectorised environments (on-policy algorithms)")
    p.add_argument("--eval-every", type=_count(1, 10**9), default=10_000, help="steps between success measurements")
    p.add_argument("--eval-episodes", type=_count(1, MAX_EPISODES), default=20)
    p.add_argument("--hp", type=_hyperparameter, action="append", default=[], metavar="KEY=VALUE",
                   help="override one of the algorithm's hyper-parameters (YAML value), e.g. --hp n_steps=2048")
    p.add_argument("--out", help="experts root (default: $HARNESS_EXPERTS or experts/trained)")
    p.add_argument("--restart", action="store_true", help="train afresh over a checkpoint of another config")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_expert_train)

    p = sub.add_parser("expert-success", help="expert success rates (no rendering) beside the paper's")
    p.add_argument("--suite", required=True)
    p.add_argument("--tasks", default="all", help="'all' (paper tasks), a group, or a comma list")
    p.add_argument("--episodes", type=_count(1, MAX_EPISODES), default=50, help="attempts per task")
    p.add_argument("--seed", type=_count(0, seeding.MAX_SEED), default=0)
    p.add_argument("--out", required=True, help="output directory for the CSV and Markdown table")
    p.set_defaults(func=cmd_expert_success)

    p = sub.add_parser("train", help="train and evaluate one (task, policy, seed) run")
    p.add_argument("--suite", required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--policy", required=True)
    p.add_argument("--seed", type=_count(0, seeding.MAX_SEED), default=0)
    p.add_argument("--budget", default="cpu", help=f"{BUDGET_CHOICES} (default cpu)")
    _add_run_location(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("run", help="collect (cached), train, evaluate and report for every task/policy/seed")
    p.add_argument("--suite", required=True, help="a suite, a comma list, or 'all'")
    p.add_argument("--tasks", help="tasks or groups (default: the suite's paper tasks)")
    p.add_argument("--policies", help="comma list (default: the suite's comparison, `default_policies` of its "
                                      f"YAML: {','.join(DEFAULT_POLICIES)} unless the suite names its own, as "
                                      "smoke does)")
    p.add_argument("--seeds", type=_count(1, MAX_SEEDS_PER_RUN), default=1,
                   help="number of training seeds (paper: 3)")
    p.add_argument("--first-seed", type=_count(0, seeding.MAX_SEED), default=0)
    p.add_argument("--budget", help=f"{BUDGET_CHOICES} (default: the suite's `default_budget`, {DEFAULT_BUDGET} "
                                    "unless it names its own, as smoke does)")
    p.add_argument("--backend", choices=BACKEND_NAMES, default="local",
                   help="local: one run after another in this process (default); ray: a local Ray, or the "
                        "cluster at --address / RAY_ADDRESS")
    p.add_argument("--address", help="a Ray cluster to join (with --backend ray), e.g. ray://head:10001")
    p.add_argument("--ray-cpus", type=_count(1, 4096), default=None,
                   help="CPUs of the local Ray that --backend ray starts (default: all of this machine's)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the plan (jobs done, to resume, new; skipped entries; cost per job) and stop")
    _add_run_location(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("eval", help="evaluate a finished run's weights again")
    p.add_argument("--run", required=True, help="a run directory (holds run.json)")
    p.add_argument("--episodes", type=_count(1, MAX_EPISODES), default=20)
    p.add_argument("--workers", type=_count(1, 256), default=None)
    p.add_argument("--batch", type=_count(1, 256), default=None,
                   help="episodes a worker runs in lockstep, one batched inference for all (default: the run's "
                        "eval.batch; synchronous execution only)")
    p.add_argument("--device", type=_device, default="auto", help=f"{DEVICE_CHOICES} (default auto: CUDA when present)")
    p.add_argument("--videos", action="store_true", help="write mp4s of the first episodes")
    p.add_argument("--async", dest="asynchronous", action="store_true",
                   help="asynchronous inference: a background thread keeps predicting while actions execute")
    p.add_argument("--temporal-ensemble", type=_number(0), nargs="?", const=0.01, default=None, metavar="M",
                   help="average overlapping chunks' actions with ACT's weights exp(-M*j) (default M: 0.01)")
    p.add_argument("--option", action="append", metavar="POLICY.KEY=VALUE",
                   help="a policy option over the run's, for inference only, e.g. h3dp.hierarchical_action=false "
                        "(named in the output file; one that changes the weights' shapes fails to load, one that "
                        "acts only in training changes nothing) (repeatable)")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("bench", help="benchmarks on this machine")
    bench = p.add_subparsers(dest="bench", required=True)
    p = bench.add_parser("inference", help="control rate of policies, synchronous vs asynchronous inference")
    p.add_argument("--suite", default="metaworld")
    p.add_argument("--task", default="button-press-topdown")
    p.add_argument("--policies", default="dp,dp3,h3dp")
    p.add_argument("--budget", default="cpu", help=f"{BUDGET_CHOICES} (model sizes; default cpu)")
    p.add_argument("--steps", type=_count(1, 1_000_000), default=200, help="environment steps per policy and mode")
    p.add_argument("--out", default="runs/bench", help="writes inference_speed.csv here (the report reads it)")
    p.add_argument("--device", type=_device, default="cpu", help=f"{DEVICE_CHOICES} (default cpu)")
    p.add_argument("--threads", type=_count(1, 1024), default=1,
                   help="torch intra-op threads in every mode (default 1)")
    p.add_argument("--option", action="append", metavar="POLICY.KEY=VALUE", help="as in `harness run`")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_bench_inference)

    p = sub.add_parser("analyze", help="analyses of finished runs")
    analyze = p.add_subparsers(dest="analysis", required=True)
    p = analyze.add_parser("spectrum", help="DFT of the action chunk at each stage boundary while denoising")
    p.add_argument("--run", required=True, help="a finished run directory of a diffusion policy")
    p.add_argument("--samples", type=_count(1, 100_000), default=64, help="observation windows from the run's demos")
    p.add_argument("--out", help="output directory (default: RUN/analysis)")
    p.set_defaults(func=cmd_analyze_spectrum)
    p = analyze.add_parser("reliance", help="the final weights' loss with each input shuffled on its own "
                           "(RGB, depth, point cloud, proprioception) on the run's held-out windows")
    p.add_argument("--run", required=True, help="a finished run directory whose budget probes vision")
    p.add_argument("--device", type=_device, help=f"{DEVICE_CHOICES} (default: the one the run trained on, where "
                   "the probe's noise was drawn)")
    p.set_defaults(func=cmd_analyze_reliance)
    p = analyze.add_parser("fit", help="the final weights' executed-action error against the demonstrator's on the "
                           "run's training demos and held-out demos (unseen layouts), with and without its images")
    p.add_argument("--run", required=True, help="a finished run directory")
    p.add_argument("--device", type=_device, help=f"{DEVICE_CHOICES} (default: the one the run trained on)")
    p.add_argument("--seed", type=_count(0, 2**31 - 1), default=0,
                   help="the reverse process's noise and the derangement of the images (default 0)")
    p.add_argument("--option", action="append", metavar="POLICY.KEY=VALUE",
                   help="an inference-only policy option over the run's, e.g. h3dp.hierarchical_action=false "
                   "(repeatable; written to offline_fit_<option>.json)")
    p.set_defaults(func=cmd_analyze_fit)

    p = sub.add_parser("export", help="copy the small records of finished runs (run.json, its logs, "
                       "re-evaluations and analyses; never weights) into a folder to commit, laid out "
                       "as a results store")
    p.add_argument("--runs", default="runs", help="a results store (default: runs)")
    p.add_argument("--into", required=True, help="the folder to copy into, e.g. results/<study>; a file already "
                   "there that differs is an error, and nothing is copied")
    p.add_argument("--dry-run", action="store_true", help="list what would be copied, write nothing")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("report", help="tables (LaTeX, Markdown, CSV) and figures from finished runs")
    p.add_argument("--runs", default="runs")
    p.add_argument("--out", default="runs/report", help="where the tables go (default: runs/report, where "
                                                         "`harness run` writes them)")
    p.add_argument("--table", action="append", help="table name(s), comma list or repeated (default: all); "
                   + ", ".join(TABLE_NAMES))
    p.add_argument("--all", action="store_true", help="every table (the default)")
    p.add_argument("--compare-paper", action="store_true", help="add a column: ours minus the paper's")
    p.add_argument("--ci", action="store_true",
                   help="an intervals_<suite> table: our methods' mean and IQM with rliable's percentile "
                        "stratified-bootstrap intervals (nominal 95%%; 'range' where too few runs give no bound), "
                        "and a probability-of-improvement figure; needs the `stats` extra")
    p.add_argument("--older-code", action="store_true",
                   help="with --ci: rows of older policy code enter the intervals and the figure too, under "
                        "their own labels (by default only the current code's do, except in a suite without any "
                        "run of the current code, where every row does)")
    p.set_defaults(func=cmd_report)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so runs record their status and close their worker pools."""


def _terminate(signum, frame):
    raise Terminated()


class _AbandonedTasks(logging.Filter):
    """Drops asyncio's "Task was destroyed but it is pending!" and nothing else."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Task was destroyed but it is pending")


def _silence_abandoned_reads() -> None:
    """After Ctrl-C or SIGTERM, zarr's reads still in flight on its I/O thread are abandoned on
    purpose; asyncio would log each as "Task was destroyed but it is pending!" when the interpreter
    exits, burying the one line that says why the process stopped. Other asyncio errors still show.
    A signal that lands while zarr's sync wrapper has made a read's coroutine but not yet handed it to
    the loop leaves that coroutine unawaited, and Python warns so (four lines a coroutine) when the
    traceback holding it is freed: those warnings are the same abandoned reads and are dropped too."""
    logging.getLogger("asyncio").addFilter(_ABANDONED_TASKS)  # one instance: a second call adds nothing
    warnings.filterwarnings("ignore", message=r"coroutine '.*' was never awaited", category=RuntimeWarning)


_ABANDONED_TASKS = _AbandonedTasks()


def main(argv: list[str] | None = None) -> int:
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main_thread else None
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except HarnessError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk or a read-only folder met where no check above names it
        print(f"error: {exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else f"error: {exc}",
              file=sys.stderr)
        return 1
    except Terminated:
        _silence_abandoned_reads()
        print("error: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        _silence_abandoned_reads()
        print("error: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
