"""`harness report --ci`: how sure our rows are, computed with rliable (Agarwal et al., "Deep RL at
the Edge of the Statistical Precipice", NeurIPS 2021), the field's statistics library, the way its
authors use it: over (seed, task) scores of a suite, never per task from a handful of seeds (with 3
seeds a per-task percentile bootstrap is just the seeds' min and max).

Per suite, over the tasks every one of our methods (of the current code) ran: the mean and the
interquartile mean (IQM) of the per-seed, per-task scores with 95% stratified-bootstrap intervals
(seeds resampled within each task), and the probability of improvement P(X > Y) for each pair of
our methods with at least 2 seeds each (the Mann-Whitney statistic averaged over tasks), as a
figure. The intervals cover seed-to-seed and task variation of the per-seed metric; the episode
noise inside each evaluation and the optimism of a top-k over evaluations are inside that metric.
The paper's rows are printed numbers without their runs: they get no interval. One seed: "n=1".
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd

from harness.atomic import write_atomic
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
        from harness.errors import HarnessError

        raise HarnessError("--ci needs rliable: pip install -e '.[stats]'") from exc
    return library, metrics


def _estimate(scores, func, reps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """rliable's point estimate and 95% interval of `func` over `scores` (a matrix, or a pair of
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


def score_matrices(runs: pd.DataFrame, method_of) -> tuple[dict[RowKey, np.ndarray], list[str]]:
    """Per method, its (seed x task) success fractions over the tasks all methods ran, with the
    seeds every one of those tasks has (rliable's stratified bootstrap needs equal runs per task)."""
    by_method = {method_of(row): group for row, group in
                 runs.groupby(["policy", "budget", "note"], sort=False)}
    tasks = sorted(set.intersection(*(set(g.task) for g in by_method.values()))) if by_method else []
    matrices = {}
    for method, group in by_method.items():
        group = group[group.task.isin(tasks)]
        seeds = sorted(set.intersection(*(set(g.seed) for _, g in group.groupby("task")))) if tasks else []
        if seeds:
            table = group.pivot_table(index="seed", columns="task", values="success", aggfunc="first")
            matrices[method] = table.loc[seeds, tasks].to_numpy(dtype=np.float64) / 100
    return {m: matrices[m] for m in ordered(matrices)}, tasks


def aggregate_table(matrices: dict[RowKey, np.ndarray], tasks: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Mean and IQM over (seed, task) scores with 95% stratified-bootstrap intervals: (cells, means)."""
    _, metrics = _rliable()

    def aggregates(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)])

    cells, means = {}, {}
    for method, scores in matrices.items():
        point, interval = _estimate(scores, aggregates)
        (mean, iqm), (low, high) = 100 * point, 100 * interval
        seeds = scores.shape[0]
        spread = [f" [{lo:.1f}, {hi:.1f}]" if seeds > 1 else " (n=1)" for lo, hi in zip(low, high, strict=True)]
        cells[method] = {"mean": f"{mean:.1f}{spread[0]}", "IQM": f"{iqm:.1f}{spread[1]}",
                         "seeds x tasks": f"{seeds} x {len(tasks)}"}
        means[method] = {"mean": mean, "IQM": iqm, "seeds x tasks": np.nan}
    return pd.DataFrame(cells).T, pd.DataFrame(means).T


def improvement_figure(matrices: dict[RowKey, np.ndarray], suite: str, out: Path) -> Path | None:
    """P(X > Y) with 95% intervals for every pair of our methods (X before Y in the paper's order)."""
    _, metrics = _rliable()
    pairs = [(x, y) for x, y in itertools.combinations(matrices, 2)
             if matrices[x].shape[0] > 1 and matrices[y].shape[0] > 1]  # one seed has no spread to compare
    if not pairs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    estimates = {}
    for x, y in pairs:
        point, interval = _estimate((matrices[x], matrices[y]), metrics.probability_of_improvement,
                                    IMPROVEMENT_REPS)
        estimates[(x, y)] = (float(point), interval.ravel())
    fig, ax = plt.subplots(figsize=(10, 0.6 * len(pairs) + 1.4))
    for i, (p, (low, high)) in enumerate(estimates.values()):
        ax.errorbar(p, i, xerr=[[p - low], [high - p]], fmt="o", capsize=4, color=plt.cm.tab10(i % 10))
        ax.text(1.02, i, f"{p:.2f} [{low:.2f}, {high:.2f}]", va="center", fontsize=8,
                transform=ax.get_yaxis_transform())
    ax.set_yticks(range(len(pairs)), [f"{x.label()}  >  {y.label()}" for x, y in pairs], fontsize=8)
    ax.axvline(0.5, color="gray", ls="--", lw=1)
    ax.set_xlim(-0.03, 1.03)
    ax.set_xlabel("P(X > Y): probability that a run of X beats a run of Y on a task (95% CI)")
    ax.invert_yaxis()
    ax.set_title(f"{suite}: probability of improvement over seeds and tasks (rliable)", fontsize=10)
    fig.tight_layout()
    path = out / f"probability_of_improvement_{suite}.png"
    # "tight": long method labels and the values right of the axes stay inside the image.
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight"))
    plt.close(fig)
    return path
