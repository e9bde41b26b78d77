"""Our runs aggregated over seeds, the paper's rows beside them, and the tables built from them:
the summary (Table 1's aggregation), the per-task table and what each row cost."""

from __future__ import annotations

import numpy as np
import pandas as pd

from harness.evaluate.metrics import across_seeds, paper_average, top_k_kind
from harness.report import paper
from harness.report.load import current_code_rows
from harness.report.tables import POLICY_OF_METHOD, RowKey, format_cell, method_key, ordered, row_source


def aggregate(runs: pd.DataFrame) -> pd.DataFrame:
    rows = []
    keys = ["suite", "group", "task", "policy", "budget", "note"]
    for (suite, group, task, policy, budget, note), df in runs.groupby(keys, sort=False):
        mean, std = across_seeds(df["success"].tolist())
        std = std if len(df) > 1 else np.nan  # one seed has no spread to show
        rows.append({"suite": suite, "group": group, "task": task, "policy": policy, "budget": budget, "note": note,
                     "method": method_key(policy, budget, note), "source": "ours", "success_mean": mean,
                     "success_std": std, "n_seeds": len(df), "untrained_mean": df["untrained"].mean(),
                     "current_code": bool(df.current_code.all())})
    return pd.DataFrame(rows)


def paper_rows(runs: pd.DataFrame) -> pd.DataFrame:
    """The paper's per-task rows of the benchmarks our runs' suites reproduce (their YAML's `benchmark`)."""
    table = paper.load("results_per_task")
    benchmarks = {} if runs.empty else {b: s for s, b in zip(runs.suite, runs.benchmark, strict=True) if b}
    table = table[table.benchmark.isin(benchmarks)]
    return pd.DataFrame({
        "suite": table.benchmark.map(benchmarks), "group": table.group.str.lower(), "task": table.task,
        "policy": table.method.map(lambda m: POLICY_OF_METHOD.get(m, m)), "budget": "paper",
        "method": table.method.map(lambda m: RowKey(m, "paper")), "source": "paper",
        "success_mean": table.success_rate.astype(float),
        "success_std": np.nan, "n_seeds": 3, "untrained_mean": np.nan, "current_code": True})

COST_NOTE = ("\nFinished runs, one per seed (failed, interrupted and repeated runs are not counted). Per run: the "
             "wall clock of its training, probes and evaluations (an evaluation beside the epochs counted once) "
             "over every session that ran them (set-up and work lost to an interruption left out); for a record "
             "older than that field, its epochs' and evaluations' seconds summed where they did not overlap, else "
             "its one session, set-up included, if it ran in one. CPU: the run's process and its evaluation "
             "workers, summed likewise.\n")


def cost_table(runs: pd.DataFrame, suite: str) -> pd.DataFrame:
    """What each of our rows cost on `suite`: its runs, their total wall and CPU hours, and the mean
    per run; a total over fewer runs than the row has says how many it counts."""
    rows = {}
    for key, group in runs[runs.suite == suite].groupby(["policy", "budget", "note"], sort=False):
        cells = {"runs": str(len(group))}
        for column, name in (("wall_seconds", "wall"), ("cpu_seconds", "CPU")):
            known = group[column].dropna()
            counted = "" if len(known) == len(group) else f" ({len(known)} of {len(group)} runs measured)"
            cells[f"{name} (h)"] = (f"{known.sum() / 3600:.2f}" if len(known) else "—") + counted
            cells[f"{name} per run (min)"] = f"{known.mean() / 60:.1f}" if len(known) else "—"
        rows[method_key(*key)] = cells
    return pd.DataFrame.from_dict({k: rows[k] for k in ordered(rows)}, orient="index")


def per_task_table(long: pd.DataFrame, suite: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    ours = long[(long.suite == suite) & (long.source == "ours")]
    tasks = list(dict.fromkeys(ours.task))
    subset = long[(long.suite == suite) & long.task.isin(tasks)]
    means = subset.pivot_table(index="method", columns="task", values="success_mean", aggfunc="first")
    stds = subset.pivot_table(index="method", columns="task", values="success_std", aggfunc="first", dropna=False)
    means = means.reindex(index=ordered(means.index), columns=tasks)
    stds = stds.reindex(index=means.index, columns=tasks)
    seeds = subset.pivot_table(index="method", columns="task", values="n_seeds", aggfunc="first")
    seeds = seeds.reindex(index=means.index, columns=tasks).where(
        pd.Series([row_source(m) == "ours" for m in means.index], index=means.index), axis=0)
    most = seeds.max().max()
    cells = pd.DataFrame({t: [format_cell(m, s, n, most) for m, s, n in zip(means[t], stds[t], seeds[t], strict=True)]
                          for t in tasks}, index=means.index)
    return cells, means


def summary_table(long: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Mean over each group's tasks that have our runs, and the average ± std over those tasks.
    Methods and controls only (the blind control is a row of the comparison): ablation variants
    belong to their own tables."""
    from harness.budgets import ablation_variants

    long = long[~long.policy.isin(ablation_variants())]
    ours_tasks = set(zip(long[long.source == "ours"].suite, long[long.source == "ours"].task, strict=True))
    subset = long[[(s, t) in ours_tasks for s, t in zip(long.suite, long.task, strict=True)]].copy()
    subset["column"] = subset.suite + " " + subset.group
    counts = subset.groupby("column").task.nunique()
    means = subset.pivot_table(index="method", columns="column", values="success_mean", aggfunc="mean")
    means.columns = [f"{c} ({counts[c]})" for c in means.columns]
    # Averages over the tasks every one of our methods of the current code has, so the rows average
    # the same tasks (a row of older code keeps "—" rather than narrowing every other row's tasks).
    ours = current_code_rows(subset[subset.source == "ours"])
    tasks_of = [set(zip(g.suite, g.task, strict=True)) for _, g in ours.groupby("method")]
    common = set.intersection(*tasks_of) if tasks_of else set()  # none: only older code's rows
    shared = subset[[(s, t) in common for s, t in zip(subset.suite, subset.task, strict=True)]]
    complete = shared.groupby("method").task.nunique() == len(common)
    shared = shared[shared.method.map(complete).fillna(False).astype(bool)]
    # Table 1's aggregation: the mean of the group means ± their sample std across groups.
    group_means = shared.groupby(["method", "column"]).success_mean.mean()
    averages = {method: paper_average(means.values) for method, means in group_means.groupby(level="method")}
    average = pd.Series({m: a for m, (a, _) in averages.items()}, dtype=float)
    spread = pd.Series({m: s for m, (_, s) in averages.items()}, dtype=float)
    means = means.reindex(ordered(means.index))
    cells = means.apply(lambda col: col.map(lambda v: format_cell(v, np.nan)))
    n = len(common)
    cells[f"Average ({n})"] = [format_cell(average.get(m, np.nan), spread.get(m, np.nan)) for m in means.index]
    means[f"Average ({n})"] = average.reindex(means.index)
    # The paper's Table 1 as printed (all its tasks), beside our columns.
    table1 = paper.load("summary_table")
    table1.index = [RowKey(m, "paper") for m in table1.pop("method")]
    spread1 = table1.pop("Average std")
    average_column = next(c for c in table1.columns if c.startswith("Average"))
    table1 = table1.rename(columns={average_column: f"Table 1 {average_column}"})
    means = means.join(table1, how="outer").reindex(ordered(set(means.index) | set(table1.index)))
    extra = means[table1.columns].apply(lambda col: col.map(format_cell))
    printed = f"Table 1 {average_column}"
    extra[printed] = [format_cell(means.loc[m, printed], spread1.get(m, np.nan)) for m in means.index]
    cells = cells.reindex(means.index).fillna("—").join(extra)
    return cells, means


def values_phrase(runs: pd.DataFrame, column: str) -> str:
    return " / ".join(str(v) for v in sorted(set(runs[column]))) if not runs.empty else "—"


def top_k_caption(runs: pd.DataFrame) -> str:
    """What the per-seed number is, for every (k, evaluation count) among the runs: a run with k or
    fewer evaluations is captioned as the mean of its evaluations, never as a top-k."""
    if runs.empty:
        return "mean of the 5 highest"
    def phrase(k: int, n: int, protocol_k: int) -> str:
        text = {"one": "the one", "all": f"the mean of all {n} (k={k} needs more)",
                "top": f"the mean of the {k} highest" if k > 1 else "the highest"}[top_k_kind(k, n)]
        return text + (f" (k={k}: the budget's, below the protocol's {protocol_k})" if k < protocol_k else "")

    counts = runs.evaluations.map(lambda evals: sum(e.epoch > 0 for e in evals))
    return " / ".join(sorted({phrase(k, n, p) for k, n, p in zip(runs.top_k, counts, runs.protocol_k, strict=True)}))
