"""`harness report --ci`: does one method beat another where both use their visual input, and does
seeing beat the blind control?

The reading rule of the vision-reliance study (results/README.md, stated before its runs ended),
applied to the records rather than by hand, per suite and per pair of our rows at one budget (X
before Y in the tables' order; the blind control always Y):

- A row *uses vision* on a task when its reliance at the last probe (its final weights) is at least
  USES_VISION at every seed it ran there: shuffling the visual input across windows at least doubles
  its held-out loss. A control (the blind control, `control: true` in variants.yaml) has no visual
  input: beside an image row it is the floor (does seeing pay?) and is never asked to use any; two
  controls are not paired.
- The pair is compared over the tasks both rows ran with at least MIN_RUNS seeds each (the study's
  design: 3) where every image row of the pair uses vision; each task both ran that is left out is
  said, with why. Over those tasks: rliable's probability of improvement P(X > Y) with its
  stratified-bootstrap interval (harness.report.intervals, the statistic of its figure), and each
  row's mean success per task.
- X beats Y when that interval lies above 0.5 and X's mean success is the higher on every compared
  task; Y beats X when it lies below 0.5 and Y's is the higher on each; anything else: no difference
  detectable at these runs. Where so few runs enter that a bootstrap bound is no bound (a draw that
  repeats every task's lowest runs of a row has a chance of 2.5% or more, counting runs and tasks only:
  (1/n)^(n m) for n runs on m tasks, so 3 runs on one task), there is no verdict. Ties are left out of
  that count: at successes near 0 many runs tie, and a tie is an outcome, not a lack of runs.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import pandas as pd

from harness.report import intervals
from harness.report.markdown import to_markdown
from harness.report.tables import RowKey, method_of, ordered
from harness.report.vision import final_reliance

USES_VISION = 1.0
MIN_RUNS = 3  # the study's seeds: with fewer, most pairs' bootstrap bounds are no bounds

NO_DIFFERENCE = "no difference detectable"
NOT_COMPARED = "not compared (no task to compare on: below)"
TOO_FEW = "no verdict: too few runs for an interval"

CAPTION = (f"Does X beat Y where both use vision (and, beside the blind control, does seeing pay)? A row uses "
           f"vision on a task when its final reliance is at least {USES_VISION:+.1f} at every seed; the blind "
           "control has no visual input and is the floor. Pairs at one budget; a pair is compared over the tasks "
           f"both ran with at least {MIN_RUNS} seeds each where each image row uses vision, with as many runs of a "
           "row on each task (its lowest seeds). P(X > Y): rliable's probability of improvement over those "
           "(run, task) scores, with its stratified-bootstrap interval (nominal 95%, which a bootstrap over a few "
           "runs covers less often). X beats Y when the interval lies above 0.5 and X's mean success is the higher "
           "on every compared task (Y beats X: below 0.5, Y's higher on each); else no difference is detectable at "
           "these runs; no verdict where a bootstrap bound is no bound (too few runs). {code} Below the table: each "
           "task both rows of a pair ran that it leaves out, with why, and each seed not scored.")

CURRENT_CODE = "Rows of the current policy code only."
OLDER_CODE = "No run of the current policy code: rows of older code, each named by its code."


@dataclass(frozen=True)
class PairComparison:
    """One pair's comparison where both use vision (module docstring): over which tasks, with what."""

    x: RowKey
    y: RowKey
    tasks: tuple[str, ...]  # the compared tasks
    runs: tuple[int, int]  # X's and Y's runs on each compared task
    means: tuple[tuple[float, float], ...]  # per compared task, X's and Y's mean success (%)
    improvement: tuple[float, float, float] | None  # P(X > Y) and its interval; None: no task compared
    too_few: bool  # so few runs of either row that a bootstrap bound is no bound (too_few_runs): no verdict
    left_out: tuple[str, ...]  # each task (or seed) left out, with why (X, Y: the pair's rows)

    @property
    def verdict(self) -> str:
        if self.improvement is None:
            return NOT_COMPARED
        if self.too_few:
            return TOO_FEW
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
        return f"{len(runs)} run{'s' if len(runs) != 1 else ''}"
    not_a_rate = runs[~runs.success.map(lambda s: isinstance(s, float | int) and math.isfinite(s))]
    if not not_a_rate.empty:
        return f"success {not_a_rate.success.iloc[0]!r} at seed {not_a_rate.seed.iloc[0]}"
    if control:
        return None
    reliance = runs.vision.map(final_reliance)
    if reliance.isna().any():
        return f"no reliance measured at seed {runs.seed[reliance.isna()].iloc[0]}"
    below = runs[reliance < USES_VISION]
    if not below.empty:
        return f"reliance {reliance[below.index[0]]:+.2f} at seed {below.seed.iloc[0]}"
    return None


def too_few_runs(runs: int, tasks: int) -> bool:
    """Whether a bootstrap over `runs` runs on each of `tasks` tasks leaves its bounds no bounds: a
    draw repeating one run on every task has a chance of (1/runs)^(runs tasks), ties aside (module
    docstring), against the interval's tail."""
    return (1 / runs) ** (runs * tasks) >= (1 - intervals.CONFIDENCE) / 2


def _unscored_lines(unscored: list[intervals.Unscored], letter: str) -> list[str]:
    return [f"{u.task} ({letter}: seed{'s' if len(u.seeds) > 1 else ''} {', '.join(map(str, u.seeds))} "
            f"not scored, as many runs as on {u.fewest_task}: {u.runs_each})" for u in unscored]


def compare_pairs(runs: pd.DataFrame) -> list[PairComparison]:
    """Every pair of rows at one budget among `runs` (one suite), compared where both use vision."""
    groups = {method_of(key): group for key, group in runs.groupby(["policy", "budget", "note"], sort=False)}
    controls = {key for key, group in groups.items() if _is_control(group.policy.iloc[0])}
    # The controls last: each image row is X against them, the floor.
    rows = [key for key in ordered(groups) if key not in controls] + ordered(controls)
    comparisons = []
    for x, y in itertools.combinations(rows, 2):
        if x.budget != y.budget or {x, y} <= controls:
            continue
        tasks, left_out = [], []
        for task in sorted(set(groups[x].task) & set(groups[y].task)):
            why = [f"{letter}: {reason}" for letter, key in (("X", x), ("Y", y)) if (reason := _why_not_compared(
                groups[key][groups[key].task == task], key in controls)) is not None]
            if why:
                left_out.append(f"{task} ({'; '.join(why)})")
            else:
                tasks.append(task)
        if not tasks:
            comparisons.append(PairComparison(x, y, (), (0, 0), (), None, False, tuple(left_out)))
            continue
        pair = pd.concat([groups[x], groups[y]])
        scores = intervals.score_matrices(pair[pair.task.isin(tasks)], method_of, tasks)
        left_out += _unscored_lines(scores.unscored[x], "X") + _unscored_lines(scores.unscored[y], "Y")
        matrices = scores.matrices
        # (the matrices hold fractions: back to percent, without the float noise of the round trip)
        means = tuple((round(100 * float(matrices[x][:, i].mean()), 9), round(100 * float(matrices[y][:, i].mean()), 9))
                      for i in range(len(tasks)))
        too_few = any(too_few_runs(matrices[key].shape[0], len(tasks)) for key in (x, y))
        comparisons.append(PairComparison(x, y, tuple(tasks), (matrices[x].shape[0], matrices[y].shape[0]), means,
                                          intervals.probability_of_improvement(matrices[x], matrices[y]), too_few,
                                          tuple(left_out)))
    return comparisons


def comparison_markdown(comparisons: list[PairComparison], suite: str, current_code: bool = True,
                        older_rows: tuple[str, ...] | list[str] = ()) -> str:
    """The suite's pairs as a Markdown table, each pair's left-out tasks and seeds listed below it,
    then the rows of older code left out."""
    rows = []
    for c in comparisons:
        rows.append({
            "X": c.x.label(), "Y": c.y.label(),
            "compared tasks": ", ".join(c.tasks) or "—",
            "runs each task (X, Y)": f"{c.runs[0]}, {c.runs[1]}" if c.tasks else "—",
            "mean success X / Y (%), per task": "; ".join(f"{mx:.1f} / {my:.1f}" for mx, my in c.means) or "—",
            "P(X > Y) [95%]": "—" if c.improvement is None else "{:.2f} [{:.2f}, {:.2f}]".format(*c.improvement),
            "verdict": c.verdict,
        })
    notes = [f"- {c.x.label()} (X) vs {c.y.label()} (Y), left out: {'; '.join(c.left_out)}"
             for c in comparisons if c.left_out]
    notes += [f"- {row}: left out, not the current policy code" for row in older_rows]
    caption = CAPTION.format(code=CURRENT_CODE if current_code else OLDER_CODE)
    return (f"{suite}: {caption}\n\n" + (to_markdown(pd.DataFrame(rows)) if rows else "(no pair at one budget)\n")
            + ("\n" + "\n".join(notes) + "\n" if notes else ""))
