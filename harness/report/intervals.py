"""`harness report --ci`: how sure our rows are, computed with rliable (Agarwal et al., "Deep RL at
the Edge of the Statistical Precipice", NeurIPS 2021), the field's statistics library, the way its
authors use it: over the (run, task) scores of a suite.

Per suite, over the tasks every one of our methods (of the current code) ran: the mean and the
interquartile mean (IQM) of the per-seed, per-task scores with stratified percentile-bootstrap
intervals (runs resampled within each task, the tasks held fixed), and the probability of
improvement P(X > Y) + P(X = Y)/2 for each pair of our methods with at least 2 runs each (the
Mann-Whitney statistic averaged over tasks), as a figure. The intervals cover run-to-run (seed)
variation on these tasks, not task variation; the episode noise inside each evaluation is inside the
per-seed metric, and so is the upward bias of a top-k over evaluations, which no interval corrects.
The paper's rows are printed numbers without their runs: they get no interval. One run: "n=1".

The 95% is nominal: a percentile bootstrap over a few runs covers less. With very few runs a bound is
no bound at all: when a draw that repeats the lowest runs of every task has a chance of 2.5% or more
(untied, n runs on m tasks: (1/n)^(n m) >= 0.025, i.e. 3 runs on one task, 2 runs on one or two;
ties at a task's lowest make it likelier), the lower bound is the lowest mean a draw can take, the
mean of each task's lowest run; likewise the upper. Such a cell says "range a-b" when both bounds
are at those extremes, and marks "[a, b]†" when one is.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from harness.atomic import write_atomic
from harness.errors import HarnessError
from harness.report.tables import RowKey, ordered

CONFIDENCE = 0.95
# Bootstrap replications (the generator is seeded, so the same runs give the same report). The
# probability of improvement runs a Mann-Whitney test per task per replication: it takes the 2,000
# of rliable's own examples; the means, which are cheap, take more.
REPS = 5_000
IMPROVEMENT_REPS = 2_000
SEED = 0


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError as exc:
        raise HarnessError("--ci needs rliable: pip install -e '.[stats]'") from exc
    return library, metrics


def _estimate(scores, func, reps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """rliable's point estimate and percentile interval (nominal 95%) of `func` over `scores` (a matrix, or a pair of
    matrices for a probability of improvement), from a seeded generator."""
    import warnings

    library, _ = _rliable()
    # rliable 1.2's stratified bootstrap draws its indices from numpy's global generator (its
    # random_state argument reaches only arch's own): seed that, and give the caller's state back.
    state = np.random.get_state()
    np.random.seed(SEED)
    try:
        with warnings.catch_warnings():  # arch deprecates the RandomState argument rliable 1.2 passes
            warnings.simplefilter("ignore", FutureWarning)
            point, interval = library.get_interval_estimates({"x": scores}, func, reps=reps or REPS,
                                                             confidence_interval_size=CONFIDENCE,
                                                             random_state=np.random.RandomState(SEED))
    finally:
        np.random.set_state(state)
    return np.asarray(point["x"]), np.asarray(interval["x"])


@dataclass(frozen=True)
class Unscored:
    """Seeds of one method on one task that its score matrix leaves out: it takes as many runs on
    each task as on the method's fewest (`fewest_task`, `runs_each`), its lowest seeds first."""

    task: str
    seeds: tuple[int, ...]
    fewest_task: str
    runs_each: int


@dataclass
class ScoreMatrices:
    """Per method, its (run x task) success fractions over the tasks all methods share, and each run
    or method the matrices leave out, with why (the report prints them; `unscored` holds the runs
    left out per method as data, for a caller that words them its own way)."""

    matrices: dict[RowKey, np.ndarray]
    tasks: list[str]
    left_out: list[str] = field(default_factory=list)
    unscored: dict[RowKey, list[Unscored]] = field(default_factory=dict)


def score_matrices(runs: pd.DataFrame, method_of, tasks: list[str] | None = None) -> ScoreMatrices:
    """The matrices rliable takes, over `tasks` (default: those every method ran). A method without
    a run on one of them is left out. rliable's stratified bootstrap needs as many runs on each task:
    a method with more runs on some tasks keeps its lowest seeds there, as many as its fewest."""
    by_method = {method_of(row): group for row, group in
                 runs.groupby(["policy", "budget", "note"], sort=False)}
    if tasks is None:
        tasks = sorted(set.intersection(*(set(g.task) for g in by_method.values()))) if by_method else []
    matrices, left_out, unscored = {}, [], {}
    for method, group in by_method.items():
        repeated = group[group.duplicated(["task", "seed"])]
        if not repeated.empty:  # load_runs keeps one run per seed and row
            raise HarnessError(f"{method.label()}: seed {repeated.seed.iloc[0]} on {repeated.task.iloc[0]} twice")
        missing = [t for t in tasks if t not in set(group.task)]
        if missing or not tasks:
            left_out.append(f"{method.label()}: no run on {', '.join(missing) or 'a task all methods share'}")
            continue
        per_task = {t: group[group.task == t].sort_values("seed") for t in tasks}
        fewest = min(per_task, key=lambda t: len(per_task[t]))
        runs_each = len(per_task[fewest])
        unscored[method] = [Unscored(task, tuple(int(s) for s in g.seed.iloc[runs_each:]), fewest, runs_each)
                            for task, g in per_task.items() if len(g) > runs_each]
        left_out += [f"{method.label()}: seed {seed} on {u.task} (as many runs as on its fewest task, "
                     f"{u.fewest_task}: {u.runs_each})" for u in unscored[method] for seed in u.seeds]
        matrices[method] = np.stack([g.success.to_numpy(dtype=np.float64)[:runs_each] / 100
                                     for g in per_task.values()], axis=1)
    return ScoreMatrices({m: matrices[m] for m in ordered(matrices)}, list(tasks), left_out, unscored)


def bounds_at_the_extremes(scores: np.ndarray) -> tuple[bool, bool]:
    """Whether a percentile bootstrap's lower (upper) bound of the mean of these (run x task) scores is
    the lowest (highest) mean a draw can take: a draw repeating the lowest runs of every task has a
    chance of prod over tasks of (k/n)^n, k the runs tied at that task's lowest, and at 2.5% or more
    the bound lands on it (likewise the highest)."""
    n = scores.shape[0]
    tail = (1 - CONFIDENCE) / 2

    def chance(extreme) -> float:
        return float(np.prod([(np.sum(column == extreme(column)) / n) ** n for column in scores.T]))

    return chance(np.min) >= tail, chance(np.max) >= tail


def too_few_for_an_interval(scores: np.ndarray) -> bool:
    """Whether either bootstrap bound of these scores' mean is no bound (`bounds_at_the_extremes`)."""
    return scores.shape[0] > 1 and any(bounds_at_the_extremes(scores))


def aggregate_table(matrices: dict[RowKey, np.ndarray], tasks: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Mean and IQM over (run, task) scores with stratified-bootstrap intervals: (cells, means). Where
    both bounds of the mean sit at the extremes a draw can take, the cell says "range" (from the mean of
    each task's lowest run to the mean of each task's highest); where one does, "†"; the IQM then
    shows its value alone."""
    _, metrics = _rliable()

    def aggregates(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)])

    cells, means = {}, {}
    for method, scores in matrices.items():
        point, interval = _estimate(scores, aggregates)
        (mean, iqm), (low, high) = 100 * point, 100 * interval
        runs = scores.shape[0]
        at_low, at_high = bounds_at_the_extremes(scores)
        if runs == 1:
            spread = [" (n=1)", " (n=1)"]
        elif at_low and at_high:
            lowest, highest = 100 * scores.min(axis=0).mean(), 100 * scores.max(axis=0).mean()
            spread = [f" (range {lowest:.1f}-{highest:.1f})", ""]
        elif at_low or at_high:
            spread = [f" [{low[0]:.1f}, {high[0]:.1f}]†", ""]
        else:
            spread = [f" [{lo:.1f}, {hi:.1f}]" for lo, hi in zip(low, high, strict=True)]
        cells[method] = {"mean": f"{mean:.1f}{spread[0]}", "IQM": f"{iqm:.1f}{spread[1]}",
                         "runs x tasks": f"{runs} x {len(tasks)}"}
        means[method] = {"mean": mean, "IQM": iqm, "runs x tasks": np.nan}
    return pd.DataFrame(cells).T, pd.DataFrame(means).T


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """P(X > Y) + P(X = Y)/2 over two (run x task) score matrices, with its stratified-bootstrap
    interval (IMPROVEMENT_REPS replications): (point, low, high)."""
    _, metrics = _rliable()
    point, interval = _estimate((x, y), metrics.probability_of_improvement, IMPROVEMENT_REPS)
    low, high = interval.ravel()
    return float(point), float(low), float(high)


def improvement_figure(matrices: dict[RowKey, np.ndarray], title: str, path: Path) -> Path | None:
    """P(X > Y) + P(X = Y)/2 with bootstrap intervals for every pair of our methods with 2 or more runs
    (X before Y in the paper's order)."""
    pairs = [(x, y) for x, y in itertools.combinations(matrices, 2)
             if matrices[x].shape[0] > 1 and matrices[y].shape[0] > 1]  # one seed has no spread to compare
    if not pairs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    estimates = {}
    for x, y in pairs:
        point, low, high = probability_of_improvement(matrices[x], matrices[y])
        estimates[(x, y)] = (point, (low, high))
    fig, ax = plt.subplots(figsize=(10, 0.6 * len(pairs) + 1.4))
    for i, (p, (low, high)) in enumerate(estimates.values()):
        ax.errorbar(p, i, xerr=[[p - low], [high - p]], fmt="o", capsize=4, color=plt.cm.tab10(i % 10))
        ax.text(1.02, i, f"{p:.2f} [{low:.2f}, {high:.2f}]", va="center", fontsize=8,
                transform=ax.get_yaxis_transform())
    ax.set_yticks(range(len(pairs)), [f"{x.label()}  >  {y.label()}" for x, y in pairs], fontsize=8)
    ax.axvline(0.5, color="gray", ls="--", lw=1)
    ax.set_xlim(-0.03, 1.03)
    few = any(too_few_for_an_interval(matrices[m]) for pair in pairs for m in pair)
    ax.set_xlabel("P(X > Y) + P(X = Y)/2: a run of X against a run of Y on a task (ties count half); "
                  + ("too few runs for a 95% interval: the brackets are percentiles of a coarse bootstrap" if few
                     else "nominal 95% percentile-bootstrap interval"), fontsize=8)
    ax.invert_yaxis()
    runs = ", ".join(sorted({f"{matrices[m].shape[0]} runs x {matrices[m].shape[1]} task(s)"
                             for pair in pairs for m in pair}))
    ax.set_title(f"{title}: probability of improvement over runs on fixed tasks ({runs}; rliable)", fontsize=10)
    fig.tight_layout()
    # "tight": long method labels and the values right of the axes stay inside the image.
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight"))
    plt.close(fig)
    return path
