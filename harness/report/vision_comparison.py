"""`harness report --ci`: does one method beat another where both use their visual input?

The reading rule of the vision-reliance study (results/README.md, stated before its runs ended),
applied to the records rather than by hand, per suite and per pair of our rows (X before Y in the
tables' order):

- A row *uses vision* on a task when its reliance at the last probe (its final weights) is at least
  USES_VISION at every seed it ran there: shuffling the visual input across windows at least doubles
  its held-out loss. A control (the blind control, `control: true` in variants.yaml) has no visual
  input; beside an image row it is the floor (does seeing pay?) and is never asked to use any.
- The pair is compared over the tasks both rows ran with at least MIN_RUNS seeds each where every
  image row of the pair uses vision; each task left out is said with why. Over those tasks:
  rliable's probability of improvement P(X > Y) with its stratified-bootstrap interval
  (harness.report.intervals, the same statistic as its figure), and each row's mean success per task.
- X beats Y when that interval lies above 0.5 and X's mean success is the higher on every compared
  task; Y beats X when it lies below 0.5 and Y's is the higher on each; anything else: no difference
  detectable at these runs.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness.report import intervals
from harness.report.markdown import to_markdown
from harness.report.tables import RowKey, method_of, ordered
from harness.report.vision import final_reliance

USES_VISION = 1.0
MIN_RUNS = 2  # one run has no spread for a bootstrap to resample

NO_DIFFERENCE = "no difference detectable"
NOT_COMPARED = "not compared"

CAPTION = (f"Does X beat Y where both use vision? A row uses vision on a task when its final reliance is at least "
           f"{USES_VISION:+.1f} at every seed (the blind control has no visual input and is compared as the floor); "
           f"a pair is compared over the tasks both ran with at least {MIN_RUNS} seeds each where each image row "
           "uses vision. P(X > Y): rliable's probability of improvement over those (run, task) scores, with its "
           "nominal 95% stratified-bootstrap interval. X beats Y when the interval lies above 0.5 and X's mean "
           "success is the higher on every compared task (Y beats X: below 0.5, Y's higher on each); else no "
           "difference is detectable at these runs. Rows of the current policy code only; below the table, each task "
           "a pair leaves out, with why (a row's runs there, or its reliance at the seed that misses).")


@dataclass(frozen=True)
class PairComparison:
    """One pair's comparison where both use vision (module docstring): over which tasks, with what."""

    x: RowKey
    y: RowKey
    tasks: tuple[str, ...]  # the compared tasks
    runs: tuple[int, int]  # X's and Y's runs on each compared task
    means: tuple[tuple[float, float], ...]  # per compared task, X's and Y's mean success (%)
    improvement: tuple[float, float, float] | None  # P(X > Y) and its interval; None: no task compared
    left_out: tuple[str, ...]  # each task (or seed) left out, with why (X, Y: the pair's rows)

    @property
    def verdict(self) -> str:
        if self.improvement is None:
            return NOT_COMPARED
        _, low, high = self.improvement
        if low > 0.5 and all(mx > my for mx, my in self.means):
            return f"{self.x.label()} beats {self.y.label()}"
        if high < 0.5 and all(my > mx for mx, my in self.means):
            return f"{self.y.label()} beats {self.x.label()}"
        return NO_DIFFERENCE


def _is_control(policy: str) -> bool:
    from harness.budgets import variants

    return bool(variants().get(policy, {}).get("control", False))


def _why_not_compared(runs: pd.DataFrame, control: bool) -> str | None:
    """Why one row's runs on one task cannot enter a comparison, or None."""
    if len(runs) < MIN_RUNS:
        return f"{len(runs)} run"
    if control:
        return None
    reliance = runs.vision.map(final_reliance)
    if reliance.isna().any():
        return f"no reliance measured at seed {runs.seed[reliance.isna()].iloc[0]}"
    below = runs[reliance < USES_VISION]
    if not below.empty:
        return f"reliance {reliance[below.index[0]]:+.2f} at seed {below.seed.iloc[0]}"
    return None


def compare_pairs(runs: pd.DataFrame) -> list[PairComparison]:
    """Every pair of rows among `runs` (one suite, the current code's rows), compared where both use
    vision."""
    groups = {method_of(key): group for key, group in runs.groupby(["policy", "budget", "note"], sort=False)}
    controls = {key for key, group in groups.items() if _is_control(group.policy.iloc[0])}
    # The controls last: each image row is X against them, the floor.
    rows = [key for key in ordered(groups) if key not in controls] + ordered(controls)
    _, metrics = intervals._rliable()
    comparisons = []
    for x, y in itertools.combinations(rows, 2):
        tasks, left_out = [], []
        for task in sorted(set(groups[x].task) & set(groups[y].task)):
            why = [f"{letter}: {reason}" for letter, key in (("X", x), ("Y", y)) if (reason := _why_not_compared(
                groups[key][groups[key].task == task], key in controls)) is not None]
            if why:
                left_out.append(f"{task} ({'; '.join(why)})")
            else:
                tasks.append(task)
        if not tasks:
            comparisons.append(PairComparison(x, y, (), (0, 0), (), None, tuple(left_out)))
            continue
        pair = pd.concat([groups[x], groups[y]])
        scores = intervals.score_matrices(pair[pair.task.isin(tasks)], method_of, tasks)
        matrices = scores.matrices
        point, interval = intervals._estimate((matrices[x], matrices[y]), metrics.probability_of_improvement,
                                              intervals.IMPROVEMENT_REPS)
        low, high = np.asarray(interval).ravel()
        # (the matrices hold fractions: back to percent, without the float noise of the round trip)
        means = tuple((round(100 * float(matrices[x][:, i].mean()), 9), round(100 * float(matrices[y][:, i].mean()), 9))
                      for i in range(len(tasks)))
        comparisons.append(PairComparison(x, y, tuple(tasks), (matrices[x].shape[0], matrices[y].shape[0]), means,
                                          (float(point), float(low), float(high)),
                                          tuple(left_out + scores.left_out)))
    return comparisons


def comparison_markdown(comparisons: list[PairComparison], suite: str) -> str:
    """The suite's pairs as a Markdown table, each pair's left-out tasks listed below it."""
    rows = []
    for c in comparisons:
        rows.append({
            "X": c.x.label(), "Y": c.y.label(),
            "compared tasks (runs X, Y)": f"{', '.join(c.tasks)} ({c.runs[0]}, {c.runs[1]})" if c.tasks else "—",
            "mean success X / Y (%)": "; ".join(f"{mx:.1f} / {my:.1f}" for mx, my in c.means) or "—",
            "P(X > Y) [95%]": "—" if c.improvement is None else "{:.2f} [{:.2f}, {:.2f}]".format(*c.improvement),
            "verdict": c.verdict,
        })
    notes = [f"- {c.x.label()} (X) vs {c.y.label()} (Y), left out: {', '.join(c.left_out)}"
             for c in comparisons if c.left_out]
    return (f"{suite}: {CAPTION}\n\n" + to_markdown(pd.DataFrame(rows))
            + ("\n" + "\n".join(notes) + "\n" if notes else ""))
