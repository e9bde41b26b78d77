"""What `harness run` (and `harness train`) decide before any work: the suites of `--suite` (for
`all`, the paper's benchmarks this installation covers, and what it leaves out and why), each
suite's runnable tasks, the policies and budget (by default the suite's comparison, from its YAML),
the seeds, and one TrainJob per (task, policy, seed) with its resolved config."""

from __future__ import annotations

import dataclasses

from harness import registry, seeding
from harness.budgets import RunConfig, base_policy, check_option_policies, parse_options, resolve, with_options
from harness.errors import HarnessError
from harness.jobs.grid import TrainJob
from harness.report import paper
from harness.suites.base import DEFAULT_BUDGET, DEFAULT_POLICIES, Suite, SuiteConfig

Skipped = list[tuple[str, str]]  # (what, why) for each entry left out, said in the plan


def expert_reasons(suite: Suite, tasks: list[str]) -> dict[str, str]:
    """Tasks the suite's expert cannot demonstrate here (e.g. an RL expert not yet trained), from the
    expert's own `unavailable(task)` where it has one, with the reason."""
    check = getattr(registry.get("experts", suite.config.expert), "unavailable", None)
    reasons = {task: check(task) for task in tasks} if check else {}
    return {task: reason for task, reason in reasons.items() if reason}


def _expert_unavailable(suite: Suite) -> str | None:
    """Why the suite cannot run at all for want of an expert: none of its runnable paper tasks has one."""
    tasks = [t for t in suite.paper_tasks if not suite.task_unavailable(t)]
    missing = expert_reasons(suite, tasks)
    if not missing or len(missing) < len(tasks):
        return None
    return f"{len(missing)} of its tasks lack an expert here ({', '.join(missing)}): {next(iter(missing.values()))}"


def runnable_tasks(suite: Suite, tasks: list[str], skipped: Skipped) -> list[str]:
    """`tasks` less those that cannot run here (the suite's own reasons first, e.g. missing assets or a
    simulator the paper used that this suite lacks, then a missing expert), each added to `skipped`."""
    runnable = []
    experts = expert_reasons(suite, tasks)
    for task in tasks:
        reason = suite.task_unavailable(task) or experts.get(task)
        if reason:
            skipped.append((f"task {suite.name}/{task}", reason))
        else:
            runnable.append(task)
    return runnable


def _packaged_benchmark(name: str) -> str | None:
    """The benchmark a built-in suite's YAML names, for a suite that cannot be built here."""
    try:
        return SuiteConfig.packaged(name).benchmark
    except HarnessError:
        return None


def select_suites(spec: str) -> tuple[list[Suite], Skipped]:
    """The suites to run and, for `all` (the paper's benchmarks), what is left out and why: installed
    suites outside the paper (their YAML names no `benchmark`) or whose simulator is missing, and the
    paper's benchmarks (results/paper) no suite of this installation covers."""
    if spec != "all":
        return [registry.get("suites", name)() for name in spec.split(",")], []
    suites, skipped, covered = [], [], set()
    for name in registry.names("suites"):
        try:
            suite = registry.get("suites", name)()
        except HarnessError as exc:
            covered.add(_packaged_benchmark(name))
            skipped.append((f"suite {name}", str(exc)))
            continue
        covered.add(suite.config.benchmark)
        if suite.config.benchmark is None:
            skipped.append((f"suite {name}", f"not a benchmark of the paper; run it by name (--suite {name})"))
            continue
        reason = suite.unavailable() or _expert_unavailable(suite)
        if reason:
            skipped.append((f"suite {name} ({len(suite.paper_tasks)} tasks)", reason))
        else:
            suites.append(suite)
    for benchmark in sorted(set(paper.benchmarks()) - covered):
        skipped.append((f"benchmark {benchmark}", "no suite for it is installed (not yet built here)"))
    return suites, skipped


def check_policies(spec: str) -> list[str]:
    """The policies (or ablation variants) of a comma list; an unknown name fails before any work."""
    names = [p.strip() for p in spec.split(",") if p.strip()]
    if not names:
        raise HarnessError(f"--policies {spec!r} names no policy")
    for name in names:
        registry.get("policies", base_policy(name))
    return names


def run_defaults(suites: list[Suite]) -> tuple[str, list[str]]:
    """The budget and policies `harness run` uses without --budget / --policies: the suites' own
    (`default_budget`, `default_policies` of their YAML; the smoke suite: H3DP vs DP beside the blind
    control at the `quick` budget) when every suite run agrees, else the paper's Table 1 methods and
    the blind control at the `cpu` budget."""
    budgets = {s.config.default_budget for s in suites}
    policies = {tuple(s.config.default_policies) for s in suites}
    budget = budgets.pop() if len(budgets) == 1 else DEFAULT_BUDGET
    return budget, list(policies.pop() if len(policies) == 1 else DEFAULT_POLICIES)


def default_policies_phrase(policies: list[str]) -> str:
    return ("the paper's Table 1 methods and the blind control" if tuple(policies) == DEFAULT_POLICIES
            else "the suite's comparison")


def seed_range(first: int, count: int) -> list[int]:
    last = first + count - 1
    if last > seeding.MAX_SEED:
        raise HarnessError(f"--first-seed {first} with --seeds {count} reaches seed {last}; "
                           f"seeds end at {seeding.MAX_SEED}")
    return list(range(first, last + 1))


def check_options(specs: list[str] | None, policies: list[str]) -> dict:
    """`--option POLICY.KEY=VALUE` flags, each naming one of the policies run."""
    options = parse_options(specs)
    check_option_policies(options, policies, "among the policies run")
    return options


def configured(config: RunConfig, suite: Suite, camera: str | None, precision: str | None) -> RunConfig:
    """The command line's settings over the budget's: `--camera NAME`, another camera of the suite for
    demos and evaluation, and `--precision` (each changes the config hash)."""
    if camera is not None and camera != suite.config.camera:
        if camera not in suite.config.cameras:
            raise HarnessError(f"unknown camera {camera!r} for suite {suite.name}; known: "
                               f"{', '.join(suite.config.cameras)}")
        config = dataclasses.replace(config, camera=camera)
    if precision is not None and precision != config.train.precision:
        config = dataclasses.replace(config, train=dataclasses.replace(config.train, precision=precision))
    return config


def run_config(budget: str, suite: Suite, task: str, policy: str, options: dict, camera: str | None,
               precision: str | None) -> RunConfig:
    """One run's resolved config: the budget's for the task's group, the policy options, the command line's."""
    return configured(with_options(resolve(budget, suite.name, policy, suite.group_of(task)), options), suite,
                      camera, precision)


def train_jobs(suites: list[Suite], tasks: dict[str, list[str]], policies: list[str], seeds: list[int], budget: str,
               options: dict, camera: str | None, precision: str | None) -> list[TrainJob]:
    """One job per (suite, task, policy, seed), every config resolved before any work (a bad budget
    fails at once)."""
    return [TrainJob(suite, task, config, seed) for suite in suites
            for task in tasks[suite.name]
            for policy in policies
            for config in [run_config(budget, suite, task, policy, options, camera, precision)]
            for seed in seeds]
